import sys

from passive_haptics.cli.main import main

sys.exit(main())
