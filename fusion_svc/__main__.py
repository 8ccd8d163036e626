"""``python -m fusion_svc ARGS`` is ``fusion-svc ARGS`` (how the supervisor starts children)."""

import sys

from .cli import main

sys.exit(main())
