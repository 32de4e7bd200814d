"""``python -m sph_service.service``: the same as ``sph-service serve``."""

from sph_service.service.cli import main

raise SystemExit(main())
