"""``python -m benchmarks.frontier [--quick | --smoke] [--device cuda] [--budget S] [--out DIR]``."""

import sys

from benchmarks.frontier.sweep import main

sys.exit(main())
