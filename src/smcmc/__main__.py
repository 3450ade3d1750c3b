from smcmc.cli import main

raise SystemExit(main())
