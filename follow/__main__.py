from follow.cli import main

raise SystemExit(main())
