import sys

from cfmpfc.cli import main

sys.exit(main())
