"""Per-variant figures of a wedge from its metrics JSON, as a table (markdown + JSON) and a plot.

Figures (SI units; ``None`` where a variant has no value):

- ``d0``: the equivalent diameter of the liquid at frame 0, 2 sqrt(A/pi) in 2D, (6V/pi)^(1/3) in 3D [m];
- ``max_spread_diameter`` over all frames [m] and ``beta_max`` = max_spread_diameter / d0 [-];
- ``impact_speed`` = |velocity| of the first fluid body at the start [m/s], ``weber`` = rho U^2 d0 / sigma
  (None for sigma = 0) and ``reynolds`` = rho U d0 / mu [-];
- ``max_droplet_count``, ``final_droplet_count``, ``min_com_height`` [m] and ``volume_change`` (last / first
  total volume - 1) [-];
- run facts: ``status``, ``error``, ``device``, ``steps``, ``wall_time`` [s], ``skipped`` (finished before).

The plot (matplotlib on an Agg canvas, no display) shows beta_max, the largest droplet count and the
lowest centre-of-mass height against the first varied key (the norm of a vector value, e.g. the impact
speed for ``fluid.0.velocity``), one line per combination of the other keys.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..io.atomic import atomic_open

__all__ = ["PLOTTED", "summarise_variant", "write_plot", "write_summary"]

#: (figure key, axis label) of the plot's panels.
PLOTTED = (
    ("beta_max", "beta_max = D_max / D0"),
    ("max_droplet_count", "largest droplet count"),
    ("min_com_height", "lowest centre-of-mass height [m]"),
)


def _numeric(value: Any) -> float | None:
    """A plottable number: the value itself, the norm of a vector, None for anything else."""
    if isinstance(value, bool):
        return float(value)
    if isinstance(value, (int, float)):
        return float(value)
    if isinstance(value, (list, tuple)) and value and all(isinstance(c, (int, float)) for c in value):
        return math.sqrt(sum(float(c) ** 2 for c in value))
    return None


def summarise_variant(spec, result: Mapping[str, Any], parsed: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the summary: the run facts of ``result`` and the figures of its metrics JSON."""
    row: dict[str, Any] = {
        "name": result.get("name"),
        "values": dict(result.get("values") or {}),
        "parsed": {k: v for k, v in parsed.items()},
        "status": result.get("status"),
        "skipped": bool(result.get("skipped")),
        "error": result.get("error"),
        "device": result.get("device"),
        "device_name": result.get("device_name"),
        "worker": result.get("worker"),
        "steps": result.get("steps"),
        "wall_time": result.get("wall_time"),
        "usd_path": result.get("usd_path"),
        "metrics_path": result.get("metrics_path"),
        "usd_problems": result.get("usd_problems"),
    }
    for key in (
        "d0",
        "max_spread_diameter",
        "beta_max",
        "impact_speed",
        "weber",
        "reynolds",
        "max_droplet_count",
        "final_droplet_count",
        "min_com_height",
        "volume_change",
    ):
        row[key] = None
    if spec.fluids:
        u = _numeric(list(spec.fluids[0].velocity))
        row["impact_speed"] = u
    path = result.get("metrics_path")
    if result.get("status") != "ok" or not path or not Path(path).is_file():
        return row
    frames = json.loads(Path(path).read_text(encoding="utf-8"))["frames"]
    if not frames:
        return row
    d = spec.dimension
    v0 = frames[0].get("total_volume") or 0.0
    d0 = (2.0 * math.sqrt(v0 / math.pi) if d == 2 else (6.0 * v0 / math.pi) ** (1.0 / 3.0)) if v0 > 0 else None
    spreads = [f["spread_diameter"] for f in frames if f.get("spread_diameter") is not None]
    heights = [f["com_height"] for f in frames if f.get("com_height") is not None]
    counts = [f["droplet_count"] for f in frames if f.get("droplet_count") is not None]
    row["d0"] = d0
    row["max_spread_diameter"] = max(spreads) if spreads else None
    row["beta_max"] = row["max_spread_diameter"] / d0 if spreads and d0 else None
    row["max_droplet_count"] = max(counts) if counts else None
    row["final_droplet_count"] = counts[-1] if counts else None
    row["min_com_height"] = min(heights) if heights else None
    v_end = frames[-1].get("total_volume")
    row["volume_change"] = v_end / v0 - 1.0 if v0 and v_end is not None else None
    rho, mu, sigma = spec.physics.density, spec.physics.viscosity, spec.physics.surface_tension
    u = row["impact_speed"]
    if d0 and u is not None:
        row["reynolds"] = rho * u * d0 / mu if mu > 0 else None
        row["weber"] = rho * u * u * d0 / sigma if sigma > 0 else None
    return row


def _g(x: Any, scale: float = 1.0) -> str:
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x * scale:.4g}"
    return str(x)


def _markdown(rows: Sequence[Mapping[str, Any]], keys: Sequence[str], title: str) -> str:
    head = [
        "variant",
        *keys,
        "status",
        "device",
        "steps",
        "wall [s]",
        "D0 [mm]",
        "D_max [mm]",
        "beta_max",
        "U [m/s]",
        "We",
        "Re",
        "droplets (max)",
        "error",
    ]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        status = r["status"] + (" (done before)" if r.get("skipped") else "")
        cells = [
            r["name"],
            *(r["values"].get(k, "") for k in keys),
            status,
            _g(r["device"]),
            _g(r["steps"]),
            _g(r["wall_time"]),
            _g(r["d0"], 1e3),
            _g(r["max_spread_diameter"], 1e3),
            _g(r["beta_max"]),
            _g(r["impact_speed"]),
            _g(r["weber"]),
            _g(r["reynolds"]),
            _g(r["max_droplet_count"]),
            (r["error"] or "").replace("|", "/"),
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines) + "\n"


def write_summary(
    out_dir: str | Path,
    rows: Sequence[Mapping[str, Any]],
    keys: Sequence[str],
    extra: Mapping[str, Any] | None = None,
    title: str = "wedge",
) -> tuple[Path, Path]:
    """Write ``wedge_summary.json`` and ``wedge_summary.md`` in ``out_dir`` (atomically); returns both paths."""
    out = Path(out_dir)
    data = {**(extra or {}), "keys": list(keys), "variants": list(rows)}
    jpath, mpath = out / "wedge_summary.json", out / "wedge_summary.md"
    with atomic_open(jpath) as fh:
        json.dump(data, fh, indent=1, default=str)
    with atomic_open(mpath) as fh:
        fh.write(_markdown(rows, keys, title))
    return jpath, mpath


def write_plot(
    path: str | Path, rows: Sequence[Mapping[str, Any]], keys: Sequence[str], title: str = "wedge"
) -> Path | None:
    """The PNG of :data:`PLOTTED` against the first varied key; None if matplotlib is missing or nothing ran."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        return None
    ok = [r for r in rows if r["status"] == "ok"]
    if not ok or not keys:
        return None
    xkey = keys[0]
    xs_num = [_numeric(r["parsed"].get(xkey)) for r in ok]
    categorical = any(x is None for x in xs_num)
    labels = sorted({r["values"][xkey] for r in ok}, key=lambda v: [r["values"][xkey] for r in ok].index(v))
    fig = Figure(figsize=(4.2 * len(PLOTTED), 3.6), layout="constrained")
    FigureCanvasAgg(fig)
    groups: dict[tuple, list] = {}
    for r, xn in zip(ok, xs_num, strict=True):
        other = tuple(f"{k}={r['values'][k]}" for k in keys[1:])
        x = labels.index(r["values"][xkey]) if categorical else xn
        groups.setdefault(other, []).append((x, r))
    xlabel = xkey if categorical or _numeric(ok[0]["parsed"].get(xkey)) == ok[0]["parsed"].get(xkey) else f"|{xkey}|"
    for i, (key, label) in enumerate(PLOTTED):
        ax = fig.add_subplot(1, len(PLOTTED), i + 1)
        for other, pts in groups.items():
            pts = sorted((x, r[key]) for x, r in pts if r.get(key) is not None)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=", ".join(other) or None)
        if categorical:
            ax.set_xticks(range(len(labels)), labels, rotation=30, fontsize=7)
        ax.set_xlabel(xlabel)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
        if len(groups) > 1 and i == 0:
            ax.legend(fontsize=7)
    fig.suptitle(title)
    with atomic_open(path, "wb", suffix=".png") as fh:
        fig.savefig(fh, format="png", dpi=100)
    return Path(path)
