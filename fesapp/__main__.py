from fesapp.cli import main

raise SystemExit(main())
