"""Shared pytest configuration: hypothesis profiles.

``HYPOTHESIS_PROFILE=ci`` (set by .ci/run) runs 500 examples per property; the default developer profile
``dev`` runs hypothesis's own default of 100, so that the default suite stays a few minutes long.
"""

import os

from hypothesis import HealthCheck, settings

for name, examples in (("dev", 100), ("ci", 500)):
    settings.register_profile(name, max_examples=examples, deadline=None,
                              suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "dev"))
