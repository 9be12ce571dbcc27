from exo_mj.cli import main

raise SystemExit(main())
