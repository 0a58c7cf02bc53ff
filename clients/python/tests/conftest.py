"""Fixtures: the real ``flexid serve`` on a free loopback port with a temporary store, and
a simulated recording made by ``flexid simulate`` (the simulator's plant, sensors and noise:
nothing here is measured).

The binary is ``$FLEXID_BIN``, else ``flexid`` on the PATH. Without one the tests are
skipped with the reason, unless ``FLEXID_PYTHON_TEST=1`` (CI), where that is a failure.
"""

import json
import os
import shutil
import subprocess
import threading

import numpy as np
import pytest

from flexid_client import Client

REQUIRED = os.environ.get("FLEXID_PYTHON_TEST") == "1"


def flexid_bin():
    exe = os.environ.get("FLEXID_BIN") or shutil.which("flexid")
    if not exe or not os.path.exists(exe):
        msg = "no flexid binary: set FLEXID_BIN or put `flexid` on the PATH (cargo install --path .)"
        if REQUIRED:
            pytest.fail("FLEXID_PYTHON_TEST=1 but " + msg)
        pytest.skip(msg)
    return exe


class Server:
    """``flexid serve`` on 127.0.0.1:0; ``url`` once it logged its address."""

    def __init__(self, tmp_path, extra=()):
        self.proc = subprocess.Popen(
            [flexid_bin(), "serve", "--bind", "127.0.0.1:0", "--log-json", "--db", str(tmp_path / "flexid.db"), *extra],
            stderr=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
        )
        self.log = []
        address = None
        for line in self.proc.stderr:
            self.log.append(line)
            try:
                address = json.loads(line).get("fields", {}).get("address")
            except ValueError:
                continue
            if address:
                break
        if not address:
            self.proc.wait(10)
            raise RuntimeError("flexid serve exited: " + b"".join(self.log).decode(errors="replace"))
        self.url = "http://" + address
        # Keep draining the log so that the server never blocks on it.
        threading.Thread(target=lambda: [self.log.append(x) for x in self.proc.stderr], daemon=True).start()

    def stop(self):
        self.proc.terminate()
        try:
            self.proc.wait(20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    s = Server(tmp_path_factory.mktemp("serve"))
    yield s
    s.stop()


@pytest.fixture
def client(server):
    return Client(server.url)


@pytest.fixture(scope="session")
def recording(tmp_path_factory):
    """``parked_prbs`` for 2 s of simulated time at 10 kHz: (samples ``t,u,f,ddy,y`` as an
    (n, 5) array, the truth at the last sample as a dict)."""
    d = tmp_path_factory.mktemp("sim")
    out, truth = d / "samples.csv", d / "truth.csv"
    subprocess.run(
        [flexid_bin(), "simulate", "--scenario", "parked_prbs", "--duration", "2", "--out", str(out), "--truth", str(truth)],
        check=True,
        capture_output=True,
    )
    samples = np.genfromtxt(out, delimiter=",", names=True)
    tr = np.genfromtxt(truth, delimiter=",", names=True)
    arr = np.column_stack([samples[k] for k in ("t", "u", "f", "ddy", "y")])
    last = {k: float(tr[k][-1]) for k in tr.dtype.names}
    return arr, last
