import os

os.environ.setdefault("MPLBACKEND", "Agg")

# Property-based tests (tests/test_properties.py): "ci" by default, bounded for the suite's time
# budget; HYPOTHESIS_PROFILE=thorough for many more examples (docs/reliability.md).
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile(
    "ci", max_examples=100, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("thorough", max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
