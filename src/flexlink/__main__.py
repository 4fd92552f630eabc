import sys

from flexlink.cli import main

sys.exit(main())
