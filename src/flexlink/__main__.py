import sys

from flexlink.cli import main

if __name__ == "__main__":  # a program, not an import
    sys.exit(main())
