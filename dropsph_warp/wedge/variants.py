"""The variants of a wedge: the cross product of ``--vary key=v1,v2,...`` values, each a validated scene.

Keys are the dotted keys of ``dropsph run --set`` (``physics.viscosity``, ``fluid.0.velocity``) and every
value goes through :mod:`dropsph_warp.scene_parser`'s override machinery, so a bad key or value is the
usual one-line :class:`~dropsph_warp.scene_parser.SceneError` (source ``"<file> (--vary)"``), raised
for the whole wedge before anything runs.  Values are TOML, as for ``--set``; the list is split at the
commas outside brackets and quotes (``fluid.0.velocity=[0.0,-0.5],[0.0,-1.0]`` is two values).

Each variant gets a folder ``<out>/<name>/`` holding its USD cache, metrics JSON and done marker, and a
hash of its resolved scene (everything but the file name and the output path), so a finished variant is recognised
on a re-run and a changed one is not.  No Warp here.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import re
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from ..scene_parser import SceneError, parse_scene
from ..spec import SceneSpec

__all__ = ["MAX_VARIANTS", "Variant", "VarySpec", "parse_vary", "plan_wedge", "scene_hash"]

#: A wedge larger than this is almost certainly a typo in a --vary list.
MAX_VARIANTS = 10_000
_VARY_ORIGIN = "--vary"


@dataclass(frozen=True)
class VarySpec:
    """One ``--vary``: the dotted ``key`` and its values as written (TOML text)."""

    key: str
    values: tuple[str, ...]


@dataclass(frozen=True)
class Variant:
    """One point of the cross product.

    ``values``: key -> value as written; ``parsed``: key -> the TOML value (number, list, string);
    ``spec``: the resolved scene, its ``output.path`` inside ``folder``; ``scene_hash``: see :func:`scene_hash`.
    """

    index: int
    name: str
    values: dict[str, str]
    parsed: dict[str, Any]
    spec: SceneSpec
    folder: Path
    scene_hash: str = field(default="")

    @property
    def usd_path(self) -> Path:
        return Path(self.spec.output.path)

    @property
    def done_path(self) -> Path:
        return self.folder / "done.json"


def _split_top_level(text: str) -> list[str]:
    """Split at commas that are not inside [], {} or quotes."""
    parts, depth, quote, cur = [], 0, "", []
    i = 0
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\" and quote == '"' and i + 1 < len(text):
                cur.append(text[i : i + 2])
                i += 2
                continue
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append("".join(cur).strip())
            cur = []
            i += 1
            continue
        cur.append(ch)
        i += 1
    parts.append("".join(cur).strip())
    return parts


def parse_vary(text: str, source_name: str) -> VarySpec:
    """``"key=v1,v2"`` -> :class:`VarySpec`; a malformed one raises a one-line :class:`SceneError`."""
    src = f"{source_name} ({_VARY_ORIGIN})"
    key, sep, rest = str(text).partition("=")
    key = key.strip()
    if not sep or not key:
        raise SceneError(
            f"{src}: {text!r}: a --vary must look like section.key=v1,v2,..., e.g. physics.viscosity=1e-3,2e-3 "
            'or "fluid.0.velocity=[0.0,-0.5],[0.0,-1.0]"',
            source=src,
        )
    values = _split_top_level(rest)
    if any(not v for v in values):
        raise SceneError(
            f"{src}: {key} = {rest.strip()!r}: empty value in the list (values are comma-separated)",
            source=src,
            key=key,
        )
    if len(set(values)) != len(values):
        dup = next(v for v in values if values.count(v) > 1)
        raise SceneError(f"{src}: {key} = {dup}: value listed twice", source=src, key=key)
    return VarySpec(key, tuple(values))


def _normal_key(key: str) -> str:
    """``fluid[0].radius`` and ``fluid.0.radius`` name the same key."""
    return re.sub(r"\[\s*(-?\d+)\s*\]", r".\1", key).replace(" ", "")


def scene_hash(spec: SceneSpec) -> str:
    """SHA-256 of the resolved scene as canonical JSON: every field but ``source`` and ``output.path``,
    plus the contents of mesh solids' files.

    The output path is left out so that a wedge folder can be moved and still be recognised as done.
    """
    data = asdict(spec)
    data.pop("source", None)
    data["output"].pop("path", None)
    for solid in data.get("solids", ()):
        # a mesh solid is its file's contents, not its name: an edited mesh reruns the variant
        if solid.get("shape") == "mesh" and solid.get("file"):
            try:
                solid["file_sha256"] = hashlib.sha256(Path(solid["file"]).read_bytes()).hexdigest()
            except OSError:
                solid["file_sha256"] = None
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _slug(varies: Sequence[VarySpec], values: Sequence[str]) -> str:
    """``physics.viscosity=1e-3`` -> ``viscosity_1e-3``: a readable, USD-valid variant name part."""
    parts = []
    for vs, v in zip(varies, values, strict=True):
        leaf = _normal_key(vs.key).split(".")[-1]
        text = re.sub(r"[\[\]{}\s\"']", "", v).replace(".", "p").replace(",", "_")
        parts.append(f"{leaf}_{re.sub(r'[^A-Za-z0-9_-]+', '_', text)}")
    return "_".join(parts)[:60].strip("_")


def _parsed_value(spec_text: str) -> Any:
    from ..scene_parser import _parse_override_value  # the exact reading --set gives a value

    return _parse_override_value(spec_text)


def plan_wedge(
    scene: str | Path,
    varies: Sequence[str | VarySpec],
    out_dir: str | Path,
    overrides: Sequence[Any] = (),
) -> list[Variant]:
    """Validate the base scene and every variant; return the variants in cross-product order.

    ``overrides``: extra ``--set`` style overrides applied to every variant before its ``--vary`` values.
    Each variant's cache goes to ``<out_dir>/<name>/<scene name>.usdc``.  Raises :class:`SceneError` for the
    first problem (bad scene, bad key or value in any variant, a key varied twice, too many variants).
    """
    source_name = str(scene)
    specs = [v if isinstance(v, VarySpec) else parse_vary(v, source_name) for v in varies]
    if not specs:
        raise SceneError(
            f"{source_name} ({_VARY_ORIGIN}): nothing to vary: give at least one --vary key=v1,v2,...",
            source=f"{source_name} ({_VARY_ORIGIN})",
        )
    seen: dict[str, str] = {}
    for vs in specs:
        k = _normal_key(vs.key)
        if k in seen:
            raise SceneError(
                f"{source_name} ({_VARY_ORIGIN}): {vs.key}: varied twice (also as {seen[k]})",
                source=f"{source_name} ({_VARY_ORIGIN})",
                key=vs.key,
            )
        if k in ("output.path",):
            raise SceneError(
                f"{source_name} ({_VARY_ORIGIN}): {vs.key}: cannot be varied (each variant writes to "
                "its own folder under --out)",
                source=f"{source_name} ({_VARY_ORIGIN})",
                key=vs.key,
            )
        seen[k] = vs.key
    total = 1
    for vs in specs:
        total *= len(vs.values)
    if total > MAX_VARIANTS:
        raise SceneError(
            f"{source_name} ({_VARY_ORIGIN}): {total} variants: at most {MAX_VARIANTS} are allowed",
            source=f"{source_name} ({_VARY_ORIGIN})",
        )
    base = parse_scene(scene, list(overrides))  # the base scene itself must be valid
    out = Path(out_dir).resolve()
    width = max(3, len(str(total - 1)))
    variants = []
    for i, combo in enumerate(itertools.product(*(vs.values for vs in specs))):
        name = f"v{i:0{width}d}"
        slug = _slug(specs, combo)
        if slug:
            name += "_" + slug
        folder = out / name
        ovs = list(overrides) + [(vs.key, v, _VARY_ORIGIN, True) for vs, v in zip(specs, combo, strict=True)]
        ovs.append(("output.path", str(folder / f"{base.name}.usdc"), "--out"))
        spec = parse_scene(scene, ovs)
        variants.append(
            Variant(
                index=i,
                name=name,
                values={vs.key: v for vs, v in zip(specs, combo, strict=True)},
                parsed={vs.key: _parsed_value(v) for vs, v in zip(specs, combo, strict=True)},
                spec=spec,
                folder=folder,
                scene_hash=scene_hash(spec),
            )
        )
    return variants
