"""``python -m dolfdens`` is the ``dolfdens`` command."""
import sys

from dolfdens.cli import main

sys.exit(main())
