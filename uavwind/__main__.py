from uavwind.cli import main

raise SystemExit(main())
