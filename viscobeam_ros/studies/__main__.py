"""``python -m viscobeam_ros.studies`` (``./dev docs``): regenerate the generated documents."""

import sys

from .documents import main

sys.exit(main())
