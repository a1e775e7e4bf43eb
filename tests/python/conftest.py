"""Paths the tests of the gyrofuse module share: the command line and the source tree, as ctest
passes them (tests/CMakeLists.txt)."""
import os
import pathlib
import subprocess

import pytest

EXE = os.environ["GYROFUSE_EXE"]
SOURCE = pathlib.Path(os.environ["GYROFUSE_SOURCE_DIR"])


def cli(*args):
    """Runs the gyrofuse command; returns (exit code, output)."""
    r = subprocess.run([EXE, *map(str, args)], capture_output=True, text=True)
    return r.returncode, r.stdout + r.stderr


@pytest.fixture(scope="session")
def simulated(tmp_path_factory):
    """60 s of the L3G4200D preset (6 gyros, 100 Hz, turntable on x) as the command writes it."""
    d = tmp_path_factory.mktemp("sim")
    csv, model, truth = d / "data.csv", d / "model.json", d / "truth.csv"
    code, out = cli("simulate", "--preset", "l3g4200d-array", "--duration", "60", "--seed", "7", "--motion", "steps",
                    "--out", csv, "--model-out", model, "--truth", truth)
    assert code == 0, out
    return {"csv": csv, "model": model, "truth": truth, "dir": d}
