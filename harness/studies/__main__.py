"""``python -m harness.studies``: the studies' own command line (`harness.studies.main`)."""
from harness.studies import main

raise SystemExit(main())
