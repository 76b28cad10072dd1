"""``python -m harness.check``: the compliance checker's command line (`harness.check.main`)."""
from harness.check import main

raise SystemExit(main())
