import sys

from applepheno.cli import main

sys.exit(main())
