"""Test-wide settings.

Hypothesis: no per-example deadline (a loaded 2-core CI machine must not turn a slow
example into a failure: speed is measured in bench/, never asserted), and in CI
(CI=true) a derandomised search, so that a submission's result does not depend on luck;
locally the search stays random and keeps finding new cases.
"""

import os

from hypothesis import settings

settings.register_profile("nwps", deadline=None, derandomize=bool(os.environ.get("CI")))
settings.load_profile("nwps")
