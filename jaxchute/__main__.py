"""`python -m jaxchute`: the command line."""

from .cli import main

raise SystemExit(main())
