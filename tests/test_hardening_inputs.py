"""Input that used to pass its checks and fail later (or hang): a Dask scheduler address that is no
scheduler, integer config fields written as floats, uncertainty ranges beyond the model's own
limits, scene keys without bounds.  Each is refused when it is read, in one line naming it."""

from __future__ import annotations

import math
import socket
import struct
import threading

import pytest

from clirun import assert_one_line_error, run_cli
from traydesign import limits, params, parallel
from traydesign import uncertainty as unc
from traydesign.waiter import scene as S

SHORT_S = 2.0  #: the connect deadline the tests pass in (the default is 30 s)


def run_with_file(tmp_path, text: str, *argv: str):
    """``run_cli(argv)`` with ``{file}`` replaced by a file ``input.toml`` holding ``text``."""
    f = tmp_path / "input.toml"
    f.write_text(text)
    return run_cli([a.replace("{file}", str(f)) for a in argv])


# --------------------------------------------------------------------------- Dask scheduler address
class Peer:
    """A TCP listener on 127.0.0.1 that answers every connection with ``reply(conn, index)`` in a
    thread of its own; closed (with every connection it accepted) by :meth:`close`."""

    def __init__(self, reply):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.address = f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"
        self.conns: list[socket.socket] = []
        self.stop = threading.Event()
        self.reply = reply
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(conn)
            threading.Thread(target=self._answer, args=(conn, len(self.conns) - 1), daemon=True).start()

    def _answer(self, conn, index):
        try:
            self.reply(conn, index)
        except OSError:
            pass

    def close(self):
        self.stop.set()
        self.sock.close()
        for c in self.conns:
            c.close()


def _silent(conn, index):
    conn.recv(1 << 16)  # reads the client's handshake, answers nothing


def _http(conn, index):
    conn.recv(1 << 16)
    conn.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")


def _random_bytes(conn, index):
    conn.sendall(bytes(range(256)) * 16)  # a first word of 0x0706050403020100 bytes: 506 PB


def _short_garbage(conn, index):
    conn.sendall(struct.pack("Q", 24) + b"\xc1" * 24)  # a plausible length, then no msgpack


def _handshake_then_silent(conn, index):
    """A real scheduler's handshake to the first connection (the probe), then silence: the
    client's own connection hangs in its handshake."""
    conn.recv(1 << 16)
    if index == 0:
        conn.sendall(parallel._handshake_bytes())
    conn.recv(1 << 16)


@pytest.fixture
def peer():
    made = []

    def make(reply):
        made.append(Peer(reply))
        return made[-1].address

    yield make
    for p in made:
        p.close()


@pytest.mark.parametrize("reply, needle", [
    (_silent, "gave no Dask handshake within 2 s"),
    (_http, "is not a Dask scheduler: it replied b'HTTP/1.1'"),
    (_random_bytes, "is not a Dask scheduler"),
    (_short_garbage, "is not a Dask scheduler"),
    (_handshake_then_silent, "did not connect within 2 s"),
])
def test_a_peer_that_is_no_scheduler_is_named_in_one_line(peer, reply, needle):
    address = peer(reply)
    with pytest.raises(ValueError, match="scheduler: ") as info:
        with parallel.executor("dask", scheduler=address, timeout_s=SHORT_S):
            pytest.fail("connected to a peer that is no scheduler")
    msg = str(info.value)
    assert needle in msg and address in msg and "\n" not in msg


def test_nothing_listening_is_a_connect_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed again: nothing listens there
    with pytest.raises(ValueError, match=r"scheduler: cannot connect to tcp://127\.0\.0\.1:\d+ within 2 s"):
        with parallel.executor("dask", scheduler=f"tcp://127.0.0.1:{port}", timeout_s=SHORT_S):
            pass


@pytest.fixture
def tcp_cluster():
    """A Dask scheduler on 127.0.0.1 (tcp, no dashboard) in this process; ``make(n)`` gives one
    with ``n`` thread workers."""
    from dask.distributed import LocalCluster

    made = []

    def make(n):
        made.append(LocalCluster(n_workers=n, threads_per_worker=1, processes=False, protocol="tcp://",
                                 host="127.0.0.1", dashboard_address=None, silence_logs=40))
        return made[-1].scheduler_address

    yield make
    for c in made:
        c.close()


def test_a_scheduler_without_workers_fails_within_the_deadline(tcp_cluster):
    address = tcp_cluster(0)
    with pytest.raises(ValueError, match=r"scheduler: .* has no worker: none joined within 2 s"):
        with parallel.executor("dask", scheduler=address, timeout_s=SHORT_S):
            pass


def test_a_real_scheduler_passes_the_probe_and_runs_the_map(tcp_cluster):
    address = tcp_cluster(1)
    info = parallel.probe_scheduler(address, parallel.time.monotonic() + 30, 30)
    assert {"python", "pickle-protocol"} <= set(info)
    with parallel.executor("dask", scheduler=address, timeout_s=30) as ex:
        assert parallel.current_executor() == "dask"
        assert parallel.pmap(abs, [-3, 1, -2]) == [3, 1, 2]
    assert ex.client.status == "closed"


def test_study_cli_against_a_silent_port_is_one_line_exit_2(peer, monkeypatch, tmp_path):
    address = peer(_silent)
    monkeypatch.setenv(parallel.SCHEDULER_TIMEOUT_ENV, "2")
    r = run_cli(["study", "robustness", "--quick", "--executor", "dask", "--scheduler", address,
                 "--out", str(tmp_path / "out")])
    assert_one_line_error(r, "scheduler:", address, "within 2 s")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("value, needle", [("soon", "expected a number"), ("0", "positive"), ("nan", "finite"),
                                           ("1e9", "above the limit")])
def test_the_timeout_override_is_checked(monkeypatch, value, needle):
    monkeypatch.setenv(parallel.SCHEDULER_TIMEOUT_ENV, value)
    with pytest.raises(ValueError, match=f"{parallel.SCHEDULER_TIMEOUT_ENV}:? .*{needle}"):
        parallel.check_executor("dask", "tcp://127.0.0.1:8786")
    monkeypatch.delenv(parallel.SCHEDULER_TIMEOUT_ENV)
    assert parallel.scheduler_timeout() == parallel.SCHEDULER_TIMEOUT_S == 30


@pytest.mark.parametrize("address", ["tcp://", "tcp://host", "tcp://host:0", "tcp://host:99999", "tcp://h:1/x",
                                     "tcp://:8786", "tcp://h:port", "ws://h:1", "inproc://x"])
def test_scheduler_addresses_are_tcp_host_port(address):
    with pytest.raises(ValueError, match="scheduler: "):
        parallel.check_executor("dask", address)


def test_ipv6_and_names_are_addresses():
    assert parallel.scheduler_host_port("tcp://[::1]:8786") == ("::1", 8786)
    assert parallel.scheduler_host_port("tcp://node-3.cluster:8786") == ("node-3.cluster", 8786)


# --------------------------------------------------------------------------- integer config fields
@pytest.mark.parametrize("text, field", [
    ("n_ropes = 3.0\n", "n_ropes"),
    ("n_ropes = 4.0\n", "n_ropes"),
    ('[object]\nshape = "cylinder"\nn_contacts = 6.0\n', "object.n_contacts"),
])
@pytest.mark.parametrize("command", [["params", "show"], ["simulate", "--duration", "1"]])
def test_integer_fields_accept_integers_only(tmp_path, text, field, command):
    """``params show`` and ``simulate`` read a config the same way: both refuse ``3.0``."""
    r = run_with_file(tmp_path, text, *command, "--config", "{file}")
    assert_one_line_error(r, f"{field} must be an integer", "input.toml")


def test_integer_fields_in_the_api():
    with pytest.raises(ValueError, match="n_ropes must be an integer"):
        params.TraySystem(n_ropes=3.0)
    assert params.TraySystem(n_ropes=5).n_ropes == 5
    import numpy as np

    assert params.TraySystem(n_ropes=np.int64(6)).anchor_points_body.shape == (6, 3)


# --------------------------------------------------------------------------- uncertainty ranges
@pytest.mark.parametrize("spec, needle", [
    ({"mu": {"dist": "uniform", "low": 0.1, "high": 50.0}}, "mu: the distribution's support [0.1, 50]"),
    ({"object_mass": {"dist": "uniform", "low": 1e-9, "high": 1e9}}, "object_mass"),
    ({"object_height": {"dist": "uniform", "low": 0.1, "high": 100.0}}, "object_height"),
    ({"length_ratio": {"dist": "uniform", "low": 0.8, "high": 1000.0}}, "length_ratio"),
    ({"swing_direction_deg": {"dist": "uniform", "low": -1e308, "high": 1e308}}, "swing_direction_deg.low"),
    ({"swing_direction_deg": {"dist": "uniform", "low": 0.0, "high": 1e4}}, "swing_direction_deg"),
    ({"a_max": {"dist": "fixed", "value": 1e-300}}, "a_max"),
    ({"a_max": {"dist": "uniform", "low": 0.8, "high": 1e3}}, "a_max"),
    ({"mu": {"dist": "normal", "mean": 0.25, "sigma": 0.03}}, "mu: a normal is unbounded"),
    ({"mu": {"dist": "normal", "mean": 0.25, "sigma": 0.03, "low": 0.1}}, "give 'high'"),
    ({"mu": {"dist": "normal", "mean": 0.25, "sigma": 1e-300, "low": 0.1, "high": 0.3}}, "mu.sigma"),
    ({"mu": {"dist": "normal", "mean": 0.25, "sigma": 1e3, "low": 0.1, "high": 0.3}}, "mu.sigma"),
    ({"mu": {"dist": "normal", "mean": 50.0, "sigma": 1.0, "low": 0.1, "high": 0.3}}, "mu.mean"),
    ({"mu": {"dist": "normal", "mean": 0.2, "sigma": 0.1, "low": 0.2, "high": 0.2}}, "low < high"),
    ({"mu": {"dist": "fixed", "value": 1e308}}, "mu.value"),
    ({"latency_periods": {"dist": "integers", "low": 0, "high": 2.0}}, "latency_periods.high must be an integer"),
    ({"latency_periods": {"dist": "fixed", "value": 10 ** 30}}, "latency_periods.value"),
    ({"com_offset": {"dist": "fixed", "x": 1e308, "y": 0.0}}, "com_offset.x"),
])
def test_uncertainty_support_must_lie_in_the_fields_range(spec, needle):
    with pytest.raises(ValueError, match="^uncertainty: ") as info:
        unc.parse(spec)
    assert needle in str(info.value), str(info.value)


def test_uncertainty_range_is_checked_when_the_file_is_loaded(tmp_path):
    r = run_with_file(tmp_path, '[mu]\ndist = "uniform"\nlow = 0.1\nhigh = 50.0\n', "study", "robustness",
                      "--uncertainty", "{file}", "--samples", "1", "--out", str(tmp_path / "o"))
    assert_one_line_error(r, "uncertainty: mu", "[0, 10]")
    assert not (tmp_path / "o").exists()


def test_the_field_ranges_are_the_models_own():
    """A model whose every field sits at its range's edge still gives systems the model accepts."""
    nom = params.preset("paper")
    edge = {}
    for name in ("object_mass", "object_height", "mu", "length_ratio", "a_max", "swing_direction_deg"):
        lo, hi = unc.field_range(name, nom)
        edge[name] = {"dist": "uniform", "low": lo, "high": hi}
    model = unc.parse(edge)
    for sys_ in unc.extreme_systems(model):
        params.validate(sys_)  # raises if a corner is outside the model's limits
    lo, hi = unc.field_range("length_ratio", nom)
    assert lo * nom.length == pytest.approx(limits.PARAM_RANGES["length"][0])
    assert hi * nom.length == pytest.approx(limits.PARAM_RANGES["length"][1])
    for seed in range(5):
        v = model.sample(seed)
        assert all(math.isfinite(x) for x in v.values())
        model.apply(v)  # a TraySystem of the sampled values: validated


def test_truncated_normal_draws_stay_in_their_window_at_the_sigma_limits():
    nom = params.preset("paper")
    lo, hi = unc.field_range("mu", nom)
    for sigma in (unc.SIGMA_MIN_REL * (hi - lo), hi - lo):
        for mean, low, high in ((0.25, 0.2, 0.3), (0.0, 9.9, 10.0), (10.0, 0.0, 0.01)):
            m = unc.parse({"mu": {"dist": "normal", "mean": mean, "sigma": sigma, "low": low, "high": high}})
            xs = [m.sample(s)["mu"] for s in range(30)]
            assert all(low <= x <= high for x in xs), (sigma, mean, xs[:3])


def test_a_rope_too_short_for_the_step_is_refused_with_dt():
    spec = {"length_ratio": {"dist": "uniform", "low": 0.01, "high": 1.0}}
    unc.parse(spec)  # inside the rope range
    with pytest.raises(ValueError, match="uncertainty: length_ratio: .* 0.003 m rope .* 0.01 s step cannot resolve"):
        unc.parse(spec, dt=0.01)
    unc.parse({"length_ratio": {"dist": "uniform", "low": 0.5, "high": 1.0}}, dt=0.01)
    unc.default()  # the built-in model is fine at the study's step
    unc.parse({}, dt=0.01)


# --------------------------------------------------------------------------- scene keys
def _numeric_keys():
    """``(table, key, default)`` of every numeric key of every scene table."""
    out = []
    for table, cls in S._CLASSES.items():
        for f in S.fields(cls):
            if f.name in S._SCHEMA[table] and not isinstance(getattr(cls(), f.name), str):
                out.append((table, f.name, getattr(cls(), f.name)))
    return out


def test_every_numeric_scene_key_has_bounds_with_a_reason():
    keys = _numeric_keys()
    assert len(keys) >= 25
    for table, key, default in keys:
        name = f"{table}.{key}"
        b = S.BOUNDS["base.home.xy" if name == "base.home" else name]
        assert b.lo < b.hi and math.isfinite(b.lo) and math.isfinite(b.hi) and len(b.why) > 10, name
        for v in (default if isinstance(default, tuple) else (default,)):
            assert b.lo <= v <= b.hi or name == "base.home", (name, v)


@pytest.mark.parametrize("table, key, default", _numeric_keys())
def test_each_numeric_scene_key_refuses_values_beyond_its_bounds(table, key, default):
    """Beyond either bound, huge, or (where the lower bound is positive) tiny: refused, named."""
    name = f"{table}.{key}"
    b = S.BOUNDS["base.home.xy" if name == "base.home" else name]
    bad = [b.hi + 1, b.lo - 1, 1e300, -1e300] + ([1e-300] if b.lo > 0 else [])
    integer = isinstance(default, int)
    for x in bad:
        x = int(x) if integer else x
        value = [x] * len(default) if isinstance(default, tuple) else x
        if name == "base.home":
            value = [x, x, 0.0]
        with pytest.raises(ValueError, match=rf"^{table}\.{key}(\[\d\])?: must be"):
            S.from_dict({table: {key: value}})


@pytest.mark.parametrize("text, field", [
    ("[camera]\nfx = 1e-300\n", "camera.fx: must be in [50, 5000]"),
    ("[base]\nmax_accel = 1e300\n", "base.max_accel: must be in [0.01, 10]"),
    ("[base]\nhome = [0.8, 2.5, 1e308]\n", "base.home[2]"),
    ("[camera]\nmin_pixels = 10000000\n", "camera.min_pixels"),
    ("[camera]\nmin_pixels = 200.0\n", "camera.min_pixels"),
    ('[[person]]\nid = "a"\nposition = [3, 3]\nfacing = 1e308\n', "person[0].facing"),
    ('[[person]]\nid = "a"\nposition = [3, 3]\nhand_up = [[0, 1e300]]\n', "person[0].hand_up[0][1]"),
    ("[retreat]\nyaw_tol = 1e-300\n", "retreat.yaw_tol"),
])
def test_scene_bounds_at_load_are_one_line_exit_2(tmp_path, text, field):
    r = run_with_file(tmp_path, text, "demo", "waiter", "--scene", "{file}")
    assert_one_line_error(r, field)
    assert "RuntimeWarning" not in r.err


def test_scene_file_must_be_a_regular_file(tmp_path):
    import os

    fifo = tmp_path / "scene.fifo"
    os.mkfifo(fifo)
    with pytest.raises(ValueError, match="scene: .* not a regular file"):
        S.load(fifo)
    with pytest.raises(ValueError, match="scene: no such file"):
        S.load(tmp_path / "missing.toml")


# --------------------------------------------------------------------------- the readers themselves
DEEP_TOML = "a = " + "[" * 600 + "]" * 600 + "\n"  #: deeper than tomllib's recursion holds
LONG_INT_TOML = "n_ropes = " + "1" * 5000 + "\n"  #: beyond Python's 4,300-digit int conversion


@pytest.mark.parametrize("text", [DEEP_TOML, LONG_INT_TOML])
@pytest.mark.parametrize("argv, name", [(["params", "show", "--config", "{file}"], "config"),
                                        (["study", "robustness", "--uncertainty", "{file}"], "uncertainty"),
                                        (["demo", "waiter", "--scene", "{file}"], "scene")])
def test_every_toml_reader_refuses_what_its_parser_cannot_hold(tmp_path, text, argv, name):
    assert_one_line_error(run_with_file(tmp_path, text, *argv), f"{name}", "malformed TOML")


def test_the_json_reader_names_its_source():
    for text, needle in (("[" * 5000, "nested too deeply"), ("1" * 5000, "4300 digits"), ("{", "line 1")):
        with pytest.raises(ValueError, match=f"^plan: p.json: malformed JSON: .*{needle}"):
            params.parse_json(text, "plan: p.json")
    assert params.parse_json('{"a": [1, 2.5]}', "x") == {"a": [1, 2.5]}
