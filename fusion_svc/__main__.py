"""``python -m fusion_svc ARGS`` is ``fusion-svc ARGS`` (how the supervisor starts children)."""

import sys

from .proc import die_with_parent

die_with_parent()  # a supervised child: before its config, its camera, anything

from .cli import main  # noqa: E402

sys.exit(main())
