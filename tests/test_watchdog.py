"""The test suite's watchdog (tests/conftest.py): a test that hangs ends its process after
EVAC_TEST_TIMEOUT seconds, with its traceback in the watchdog's log, instead of holding CI."""
import os
import subprocess
import sys
import time

from conftest import ROOT


def test_a_hanging_test_ends_its_process_with_its_traceback(tmp_path):
    (tmp_path / "test_hangs.py").write_text(
        "import time\n\n\ndef test_hangs_here():\n    time.sleep(600)\n")
    env = dict(os.environ, EVAC_TEST_TIMEOUT="2", TMPDIR=str(tmp_path),
               PYTHONPATH=os.pathsep.join([os.path.join(ROOT, "tests"), ROOT, os.environ.get("PYTHONPATH", "")]))
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-s", "-m", "pytest", "-q", "-p", "conftest", "-p", "no:cacheprovider",
                           "-p", "no:xdist", "--rootdir", str(tmp_path), str(tmp_path / "test_hangs.py")],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    took = time.monotonic() - t0
    assert proc.returncode == 1, proc.stdout + proc.stderr        # faulthandler's exit status
    assert took < 60                                              # not the test's 600 s
    log = (tmp_path / "evac-test-watchdog.log").read_text()
    assert "Timeout (0:00:02)!" in log and "test_hangs_here" in log, log
