import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import pytest
from hypothesis import settings

# reproducible property tests: the same examples on every run and machine (no example database)
settings.register_profile("kinograph", derandomize=True, database=None)
settings.load_profile("kinograph")


@pytest.fixture
def cli(capsys):
    """Run ``kinograph ARGV...`` in-process: returns (exit code, stdout, stderr)."""
    from kinograph.cli import main

    def run(argv):
        code = 0
        try:
            main(argv)
        except SystemExit as e:
            code = e.code
        out, err = capsys.readouterr()
        return code, out, err

    return run
