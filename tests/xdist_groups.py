"""The xdist group of a test file, in one place (no torch): tests/conftest.py marks the tests with it and
scripts/ci/test_durations.py sums the measured seconds per group with it.

A file is its own group (its module fixtures are built once, on one worker); the Slurm tests are one group,
since they share one node and one ``slurmctld``."""


def group_of(path: str) -> str:
    """``path``: a test file relative to the repository root, e.g. ``tests/cluster/test_cluster_eval.py``."""
    return "slurm" if path.startswith("tests/cluster/") else path
