"""Settings for the whole suite: Hypothesis profiles, and pytest's assertion rewriting for the
shared helpers of tests/helpers (a failed assert there shows its values, as in a test).

CI runs derandomized (`CI=true` selects the `ci` profile): the same examples on every run, so a
result depends on the code only. Local runs draw at random (the `dev` profile) to find new
failures; a failure found that way is pinned with `@example` next to its test.
`HYPOTHESIS_PROFILE=NAME` picks a profile by hand.
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

pytest.register_assert_rewrite("tests.helpers")

settings.register_profile("ci", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("dev", deadline=None, print_blob=True)
settings.load_profile(
    os.environ.get(
        "HYPOTHESIS_PROFILE", "ci" if os.environ.get("CI", "").lower() == "true" else "dev"
    )
)
