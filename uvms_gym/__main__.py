from uvms_gym.cli import main

raise SystemExit(main())
