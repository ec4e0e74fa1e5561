"""Per-step cost of the NMPC solvers (wrapper of ``corridor-nmpc bench solvers``)."""
from corridor_nmpc.bench_solvers import main

raise SystemExit(main())
