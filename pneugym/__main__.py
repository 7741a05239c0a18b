import sys

from pneugym.cli import main

sys.exit(main())
