"""``python -m synth.bench``: run the benchmark sections (see :mod:`synth.bench.run`)."""

import sys

from synth.bench.run import main

sys.exit(main())
