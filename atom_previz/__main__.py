import sys

from atom_previz.cli import main

sys.exit(main())
