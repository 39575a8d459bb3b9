"""The live stream (cosim/stream.py): a UDP listener on loopback receives one JSON object per logged row,
with the CSV's digits, paced or not and from a system file; nobody listening costs the run nothing."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.stream import DEFAULT_SIGNALS, UdpStream, choose_signals

H = 0.05
DOFS = ("x", "y", "z", "phi", "theta", "psi")
DEFAULT = ([f"controller.tau.{f}" for f in ("X", "Y", "Z", "K", "M", "N")] + [f"controller.d_hat.{d}" for d in DOFS]
           + [f"plant.eta.{d}" for d in DOFS] + [f"trajectory.eta_d.{d}" for d in DOFS])


@pytest.fixture(scope="module")
def fmu_dir(fmus):
    return next(iter(fmus.values())).parent


LISTEN = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)  # a free run sends in a burst
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
messages = []
while (m := s.recv(65536)) != b"stop":
    messages.append(m)
sys.stdout.write("\\n".join(m.decode() for m in messages))
"""


class Listener:
    """Every datagram that reaches 127.0.0.1:``port``, received by a process of its own (as PlotJuggler is:
    a thread of the test's would share the loop's interpreter lock)."""

    def __init__(self):
        self.process = subprocess.Popen([sys.executable, "-c", LISTEN], stdout=subprocess.PIPE, text=True)
        self.port = int(self.process.stdout.readline())

    def stop(self) -> list[dict]:
        """The messages, their numbers kept as the text they were sent as."""
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.sendto(b"stop", ("127.0.0.1", self.port))
        out, _ = self.process.communicate(timeout=30)
        return [json.loads(m, parse_float=str, parse_int=str) for m in out.splitlines()]


def csv_cells(path: Path) -> list[dict]:
    """The CSV's rows as {column: the text it holds}."""
    header, *rows = path.read_text().splitlines()
    names = header.split(",")
    return [dict(zip(names, row.split(","))) for row in rows]


def assert_messages_are_the_csv(messages: list[dict], csv: Path, signals: list[str]):
    rows = csv_cells(csv)
    assert len(messages) == len(rows)  # the initial point, then one per step, in order
    for message, row in zip(messages, rows):
        assert list(message) == ["timestamp", *signals]
        assert message["timestamp"] == row["time"]
        assert {s: message[s] for s in signals} == {s: row[s] for s in signals}  # the same digits, to the last


RUN = ["run", "--scenario", "s2_parametric", "--law", "RPD", "--quiet"]


@pytest.mark.parametrize("rtf, stop", [(1.0, 2.0), (10.0, 5.0)])
def test_a_paced_run_streams_each_step_with_the_digits_of_its_csv(fmu_dir, tmp_path, rtf, stop):
    """At real time and at 10 x: one message per row of the CSV, the simulated time as ``timestamp``, the
    default signals with the CSV's digits, no send failed, and the run paced (it ends no sooner than its
    schedule). How late its steps were is the machine's (a 5 ms period at 10 x is within one hypervisor stall
    of being missed): printed here, measured on a quiet machine by ``benchmarks/realtime.py``."""
    steps = int(round(stop / H))
    out = tmp_path / "out"
    listener = Listener()
    try:
        code = main(RUN + ["--stop", str(stop), "--fmus", str(fmu_dir), "--out", str(out), "--realtime", "--rtf",
                           str(rtf), "--stream", f"udp://127.0.0.1:{listener.port}"])
    finally:
        messages = listener.stop()
    assert code == 0
    entry = json.loads((out / "summary.json").read_text())["s2_parametric"]["RPD"]
    timing = entry["realtime"]
    sending = timing["compute_s"]["components"]["stream"]
    print(f"x{rtf:g} under {timing['scheduling']['policy']}: {len(messages)} messages, {timing['overruns']} "
          f"overruns, lateness max {timing['lateness_s']['max'] * 1e3:.2f} ms; sending took p50 "
          f"{sending['p50'] * 1e6:.0f} us, p99 {sending['p99'] * 1e6:.0f} us")
    assert entry["stream"]["signals"] == DEFAULT and entry["stream"]["sent"] == steps + 1
    assert entry["stream"]["failed"] == 0 and entry["stream"]["errors"] == {}
    assert_messages_are_the_csv(messages, out / "s2_parametric" / "RPD.csv", DEFAULT)
    assert timing["wall_s"] >= steps * H / rtf  # paced: the last message left at its deadline, not before


def test_nobody_listening_fails_nothing_and_changes_nothing(fmu_dir, tmp_path):
    """Loopback bounces a datagram to a closed port, and the next send says so (ECONNREFUSED): those sends
    are counted, the run goes on, and its results are those of a run without a stream."""
    closed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closed.bind(("127.0.0.1", 0))
    port = closed.getsockname()[1]
    closed.close()
    args = RUN + ["--stop", "2", "--fmus", str(fmu_dir), "--realtime"]
    assert main(args + ["--out", str(tmp_path / "alone")]) == 0
    assert main(args + ["--out", str(tmp_path / "streamed"), "--stream", f"udp://127.0.0.1:{port}"]) == 0
    entry = json.loads((tmp_path / "streamed" / "summary.json").read_text())["s2_parametric"]["RPD"]
    stream = entry["stream"]
    print(stream, f"{entry['realtime']['overruns']} overruns")
    assert stream["sent"] + stream["failed"] == 41 and set(stream["errors"]) <= {"ECONNREFUSED"}
    assert ((tmp_path / "streamed" / "s2_parametric" / "RPD.csv").read_text()
            == (tmp_path / "alone" / "s2_parametric" / "RPD.csv").read_text())


def test_a_system_file_streams_the_signals_asked_for_in_a_free_run(fmu_dir, tmp_path):
    """``run FILE.ssd`` free-running (as fast as it goes): every row still arrives, with the signals named
    (a full name and a pattern), in the log's order."""
    ssd = tmp_path / "system.ssd"
    assert main(["export", "--scenario", "s1_nominal", "--law", "PD", "--out", str(ssd), "--fmus", str(fmu_dir)]) == 0
    listener = Listener()
    try:
        code = main(["run", str(ssd), "--stop", "3", "--quiet", "--out", str(tmp_path / "out"), "--stream",
                     f"udp://localhost:{listener.port}", "--signals", "plant.eta.z,controller.d_hat.*"])
    finally:
        messages = listener.stop()
    assert code == 0
    csv = next((tmp_path / "out").glob("*/PD.csv"))
    signals = [f"controller.d_hat.{d}" for d in DOFS] + ["plant.eta.z"]
    assert_messages_are_the_csv(messages, csv, signals)


def test_a_message_is_json_that_plotjuggler_parses(tmp_path):
    """No NaN or Infinity (not JSON; PlotJuggler stops its server on them): null, which it skips."""
    stream = UdpStream("udp://127.0.0.1:9")
    stream.bind(["a.eta.z", "a.other", "a.tau.X", "a.d_hat.z"])
    text = stream.message(0.1, [float("nan"), 2.0, -0.0, float("inf")]).decode()
    stream.close()
    assert text == '{"timestamp":0.10000000000000001,"a.eta.z":null,"a.tau.X":-0,"a.d_hat.z":null}'
    finite = stream.message(0.1, [1e-300, 2.0, -0.0, 123456789.125]).decode()
    assert finite == '{"timestamp":0.10000000000000001,"a.eta.z":1e-300,"a.tau.X":-0,"a.d_hat.z":123456789.125}'
    assert json.loads(text) == {"timestamp": 0.1, "a.eta.z": None, "a.tau.X": 0.0, "a.d_hat.z": None}
    assert choose_signals(["p.eta.z", "p.eta_dot.z", "t.eta_d.z", "c.tau_eta.z"]) == ["p.eta.z", "t.eta_d.z"]
    assert DEFAULT_SIGNALS == ("*.eta.*", "*.eta_d.*", "*.tau.*", "*.d_hat.*")


@pytest.mark.parametrize("args, message", [
    (["--stream", "tcp://127.0.0.1:9870"], "--stream 'tcp://127.0.0.1:9870': give udp://HOST:PORT"),
    (["--stream", "udp://127.0.0.1"], "--stream 'udp://127.0.0.1': give udp://HOST:PORT"),
    (["--stream", "udp://127.0.0.1:70000"], "--stream 'udp://127.0.0.1:70000'"),
    (["--stream", "udp://no-such-host.invalid:9870"], "cannot resolve 'no-such-host.invalid'"),
    (["--signals", "plant.eta.z"], "--signals chooses what --stream sends: give --stream too"),
    (["--stream", "udp://127.0.0.1:9870", "--signals", "plant.eta.z,plant.nope*"], "--signals plant.nope*: no such "
     "output; the outputs are controller.tau.X"),
])
def test_bad_stream_options_are_refused_by_name(fmu_dir, tmp_path, capsys, args, message):
    assert main(["run", "--stop", "1", "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"] + args) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "summary.json").exists()
