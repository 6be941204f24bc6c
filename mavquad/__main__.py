"""Allow ``python -m mavquad``."""

from mavquad.cli import main

raise SystemExit(main())
