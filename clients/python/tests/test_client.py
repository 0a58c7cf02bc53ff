"""The client against the real ``flexid serve`` (see conftest.py). The samples are
**simulated** (``flexid simulate --scenario parked_prbs``: a parked axis excited by a PRBS
on the force command, fn 34.2 Hz, xi 0.05, M1 50 kg, mu 0.6, the simulator's sensor
noise); the "truth" they are compared with is the simulator's.
"""

import math
import threading

import numpy as np
import pytest

from flexid_client import STATUSES, Client, FlexidError, Gap, Parameters, pack_samples

PERIOD = 1e-4
# A starting guess 15 % off the truth in fn and M1, 20 % in mu.
INITIAL = {"fn_hz": 34.23 * 1.15, "xi": 0.05, "m1_kg": 50 * 0.85, "mu": 0.6 * 1.2}


def check_estimate(e, truth, label):
    assert e is not None, label
    assert e.status in STATUSES, (label, e.status)
    assert math.isfinite(e.fn_hz) and e.std.wn_rad_s > 0, label


def test_ndarray_is_applied_and_the_ekf_moves_to_the_truth(client, recording):
    arr, truth = recording
    a = client.create_axis("nd", PERIOD, initial=INITIAL)
    assert (a.id, a.sample_period_s, a.samples) == ("nd", PERIOD, 0)
    got = client.post_samples("nd", arr)
    assert (got.accepted, got.samples, got.gaps_bridged, got.restarts) == (len(arr), len(arr), 0, 0)
    p = client.parameters("nd")
    assert isinstance(p, Parameters)
    # Not stated, the accelerometer's noise is read off the first second (the simulator's
    # is 0.1 m/s²), and the force's (1 N; an upper bound, read high by the drive's
    # response to the PRBS's edges).
    s = client.axis("nd").sensors
    assert s["acc_noise_source"] == "read" and abs(s["acc_noise_m_s2"] / 0.1 - 1) < 0.05, s
    assert s["force_noise_source"] == "read" and 1.0 <= s["force_noise_n"] < 1.3, s
    # Packed f64 on the wire: the last time stamp comes back bit for bit.
    assert p.samples == len(arr) and p.t == arr[-1, 0] and p.u_m == arr[-1, 1]
    assert p.truth is None  # posted samples have no truth on the service's side
    for label in ("ekf", "rls"):
        check_estimate(getattr(p, label), truth, label)
    fn_true = truth["wn_rad_s"] / (2 * math.pi)
    # 2 s of PRBS from a start 15-20 % off: both identifiers within 1 % of the simulated
    # truth in fn, 10 % in xi, 2 % in M1 and 5 % in mu (measured: at most 0.25 %, 1.6 %,
    # 0.06 % and 0.6 %, see the README).
    for label in ("ekf", "rls"):
        e = getattr(p, label)
        assert abs(e.fn_hz / fn_true - 1) < 0.01, (label, e.fn_hz, fn_true)
        assert abs(e.xi / truth["xi"] - 1) < 0.10, (label, e.xi)
        assert abs(e.m1_kg / truth["m1_kg"] - 1) < 0.02, (label, e.m1_kg)
        assert abs(e.mu / truth["mu"] - 1) < 0.05, (label, e.mu)
    assert p.active in ("ekf", "rls") and p.active_estimate is getattr(p, p.active)
    assert p.observer.version >= 1


def test_dataframe_dict_and_structured_array_give_the_same_axis_as_the_ndarray(client, recording):
    pd = pytest.importorskip("pandas")
    arr, _ = recording
    cols = {k: arr[:, i] for i, k in enumerate(("t", "u", "f", "ddy", "y"))}
    # Columns in another order, and one the service does not know (left out by the client).
    df = pd.DataFrame({"ddy": cols["ddy"], "note": np.zeros(len(arr)), "f": cols["f"], "t": cols["t"], "u": cols["u"], "y": cols["y"]})
    structured = np.zeros(len(arr), dtype=[(k, "f8") for k in ("y", "t", "u", "f", "ddy")])
    for k in structured.dtype.names:
        structured[k] = cols[k]
    client.create_axis("ref", PERIOD, initial=INITIAL)
    client.post_samples("ref", arr)
    want = client.parameters("ref")
    for name, data in (("df", df), ("dict", cols), ("structured", structured)):
        client.create_axis(name, PERIOD, initial=INITIAL)
        # In several requests, too: the pipeline is the same whatever the chunking.
        got = client.post_samples(name, data, chunk=7_000)
        assert (got.accepted, got.requests) == (len(arr), math.ceil(len(arr) / 7_000)), name
        p = client.parameters(name)
        # The same records in the same order: the identifiers agree bit for bit.
        assert (p.ekf, p.rls, p.observer.params) == (want.ekf, want.rls, want.observer.params), name


def test_pack_samples_columns_and_refusals():
    names, packed = pack_samples({"t": [0.0, 1e-4], "u": [1.0, 2.0], "f": [3.0, 4.0], "ddy": [np.nan, np.nan]})
    # An all-NaN optional column is left out; little-endian f64, row-major.
    assert names == ["t", "u", "f"]
    assert packed.dtype == np.dtype("<f8") and packed.tobytes() == np.array([0, 1, 3, 1e-4, 2, 4], "<f8").tobytes()
    assert pack_samples(np.zeros((2, 4)))[0] == ["t", "u", "f", "ddy"]
    with pytest.raises(ValueError, match="missing column.*f.*found t, u, x"):
        pack_samples({"t": [0.0], "u": [0.0], "x": [0.0]})
    with pytest.raises(ValueError, match="needs `fields`"):
        pack_samples(np.zeros((2, 7)))
    with pytest.raises(ValueError, match="different lengths"):
        pack_samples({"t": [0.0, 1.0], "u": [0.0], "f": [0.0]})


def test_errors_carry_the_service_code(client, recording, server):
    arr, _ = recording
    client.create_axis("err", PERIOD)
    with pytest.raises(FlexidError) as e:
        client.create_axis("err", PERIOD)
    assert (e.value.status, e.value.code) == (409, "conflict")
    with pytest.raises(FlexidError) as e:
        client.parameters("no-such-axis")
    assert (e.value.status, e.value.code) == (404, "not_found")
    with pytest.raises(FlexidError) as e:
        client.create_axis("bad", PERIOD, initial={"fn_hz": 40, "xi": 0.05, "m1_kg": -1, "mu": 0.6})
    assert (e.value.status, e.value.code) == (400, "bad_request") and "m1" in e.value.detail.lower()
    # A 1 kHz recording (every 10th sample) posted to the 10 kHz axis.
    with pytest.raises(FlexidError) as e:
        client.post_samples("err", arr[::10][:200])
    assert (e.value.status, e.value.code) == (422, "period_mismatch")
    # A NaN force in record 5 of the second request: the index counts from the call's start.
    bad = arr[:300].copy()
    bad[205, 2] = np.nan
    with pytest.raises(FlexidError) as e:
        client.post_samples("err", bad, chunk=200)
    assert (e.value.status, e.value.code, e.value.index) == (422, "non_finite", 205)
    assert e.value.accepted == 205
    assert client.parameters("err").samples == 205
    with pytest.raises(FlexidError) as e:
        client.estimates("err", limit=0)
    assert (e.value.status, e.value.code) == (400, "bad_request")
    # Nobody listening there.
    with pytest.raises(FlexidError) as e:
        Client("http://127.0.0.1:9", timeout=2).healthy()
    assert (e.value.status, e.value.code) == (0, "connection")


def test_drift_since_and_limit_pass_through(client, recording):
    arr, _ = recording
    client.create_axis("dr", PERIOD, initial=INITIAL)
    client.post_samples("dr", arr)
    ts = [h["t"] for h in client.drift("dr")["history"]]
    assert len(ts) >= 4 and ts == sorted(ts), ts
    mid = ts[len(ts) // 2]
    assert [h["t"] for h in client.drift("dr", since=mid)["history"]] == [t for t in ts if t > mid]
    assert [h["t"] for h in client.drift("dr", since=mid, limit=2)["history"]] == ts[-2:]
    with pytest.raises(FlexidError) as e:
        client.drift("dr", limit=0)
    assert (e.value.status, e.value.code) == (400, "bad_request")


def test_estimates_since_passes_through(client, recording):
    arr, _ = recording
    client.create_axis("est", PERIOD, initial=INITIAL)
    client.post_samples("est", arr)
    full = client.estimates("est")
    ts = [h.t for h in full.history]
    # The history is decimated (every 100th sample by default) and in time order.
    assert len(ts) == len(arr) // 100 and ts == sorted(ts)
    assert full.latest is not None and full.latest.t == arr[-1, 0]
    mid = ts[len(ts) // 2]
    later = client.estimates("est", since=mid)
    assert [h.t for h in later.history] == [t for t in ts if t > mid]
    assert [h.t for h in client.estimates("est", since=mid, limit=3).history] == ts[-3:]
    cols = full.columns()
    assert np.array_equal(cols["t"], np.array(ts)) and np.all(np.isfinite(cols["y_reference_m"]))
    # The observer's TCP estimate follows the simulated TCP reference within 20 µm here
    # (measured: 9.4 µm at most).
    assert np.max(np.abs(cols["y_m"] - cols["y_reference_m"])) < 20e-6


def test_events_stream_parameters_and_gaps(client, recording):
    arr, _ = recording
    client.create_axis("ev", PERIOD, initial=INITIAL)
    client.post_samples("ev", arr[:5000])
    with client.events("ev", timeout=10) as stream:
        # Samples 6000..6049 (5 ms) lost: one `gap` event, 50 missing.
        gap = np.concatenate([arr[5000:6000], arr[6050:8000]])
        poster = threading.Thread(target=client.post_samples, args=("ev", gap))
        poster.start()
        seen = {}
        for ev in stream:
            if ev.kind == "parameters" or ev.kind not in seen:
                seen[ev.kind] = ev
            if "gap" in seen and "parameters" in seen and seen["parameters"].data.samples == 5000 + len(gap):
                break
            assert set(seen) <= {"gap", "parameters", "swap", "alarm"}, seen
        poster.join()
    g = seen["gap"].data
    assert isinstance(g, Gap) and g.missing == 50 and abs(g.t - arr[6050, 0]) < 1e-12
    assert seen["gap"].id is not None
    p = seen["parameters"].data
    assert isinstance(p, Parameters) and p.axis == "ev"


def test_token(tmp_path):
    from conftest import Server

    s = Server(tmp_path, extra=("--token", "py-secret"))
    try:
        with pytest.raises(FlexidError) as e:
            Client(s.url).axes()
        assert (e.value.status, e.value.code) == (401, "unauthorized")
        c = Client(s.url, token="py-secret")
        c.create_axis("tok", PERIOD)
        assert [a.id for a in c.axes()] == ["tok"]
        c.delete_axis("tok")
        assert c.axes() == []
    finally:
        s.stop()
