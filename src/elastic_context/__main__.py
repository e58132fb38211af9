import sys

from elastic_context.cli import main

sys.exit(main())
