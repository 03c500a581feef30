"""Fuzz probes on real runs: garbage on the ground-station links and on the HIL links of a flying
team never crashes a process nor changes the flight.

Both probes fly ``scenarios/paper_scenario1.toml`` (3 vehicles, ANFIS, lockstep, 60 s) with
``--ground-links --no-figures`` at a port offset from :func:`quadcosim.core.ports.free_offset`,
and compare with one clean run of the same scenario, options and port offset (``quadcosim run``
as a user runs it, a subprocess): the probed run must end ``done`` with exit status 0, and every
``telemetry/*.parquet`` must equal the clean run's (pyarrow ``Table.equals`` with the metadata,
and byte for byte). The other files of the results folder are compared too (``timing.json``
apart, it holds wall-clock figures) and the ones that differ are named.

1. **Ground-link fuzz** (``quadcosim run`` as a subprocess). A thread of this process sends N
   datagrams (default 120,000) from 127.0.0.1 to the six ground-link UDP ports the controller
   binds (vehicle i: ``18570 + i`` and ``14580 + i``, moved by the offset; ``core/ports.py``),
   paced to spread them over 0.7 x the clean run's flight wall time, from the moment the ports are
   bound and the team flies (``.run/status.json``) until they are closed. The mix: random bytes with MAVLink start bytes 0xFD/0xFE sown
   in; pymavlink-built MAVLink 2 frames (HEARTBEAT, PARAM_REQUEST_LIST, PARAM_SET, COMMAND_LONG
   with random commands and parameters, SET_MODE, MANUAL_CONTROL, SET_POSITION_TARGET_LOCAL_NED,
   MISSION_COUNT, to system 0..3) truncated, bit-flipped, with a wrong CRC, or signed with a
   wrong key (and a wrong CRC, unless ``--signing``); a few of those run together in one
   datagram; oversized datagrams (2,049..65,507 bytes). No datagram can steer a vehicle: each
   one is parsed beforehand as the link parses it (pymavlink, ``robust_parsing``, parser reset
   after each datagram, ``controller/groundstation/link.py``) and drawn again if a message comes
   out of it that the link would act on — any message without ``--signing``; with
   ``--signing`` (both runs then fly with ``--signing-key K --require-signing``) any message
   the link would trust (signed with K, or HEARTBEAT / RADIO_STATUS), so wrongly signed
   commands with a good CRC reach the link and must be refused.
2. **HIL-link garbage** (``run_scenario`` in this process, the runner's own code). The gateway
   is moved to another port offset (``runner.gateway_configs`` wrapped here), and a relay (a
   child process) listens where the controller connects (``4560 + i + offset``) and forwards
   each vehicle's TCP link to its gateway, cutting both directions into whole MAVLink 2 frames
   and inserting before a frame, with a fixed probability, random garbage chunks (1–200 random
   bytes, 0xFD/0xFE sown in; each checked beforehand to hold no valid frame for the project's
   parser), M (default 110,000) over the flight, in both directions: the probability is M over
   the frames of the clean run's HIL tlogs. The counts printed are those the relay inserted.

Counters: the results folder does not record the ground links' counters (``GroundLink.stats``)
nor the controller's HIL parser counters, so this script records them at their ``close()``: a
``sitecustomize`` on ``PYTHONPATH`` (a temporary folder), active only when
``QUADCOSIM_PROBE_COUNTERS`` names a file, wraps ``GroundLink.close`` and ``HilClient.close`` in
the run's processes to append the counters to that file; it changes nothing else. The gateway's
parser counters come from its ``.run/gateway0.summary.json`` (copied before a good run's
``.run/`` is removed). The kernel's receive-buffer drops of each ground-link socket (datagrams
that never reached the controller) are read from ``/proc/net/udp`` while the run flies.

Printed per probe: what was sent or inserted, what the counters say was dropped, the crashes
(a process that failed or a run not ``done``; handler exceptions the link caught are printed
apart), whether the telemetry is identical, the wall times, and the load average before and
after (``os.getloadavg``, as ``uptime`` shows it: other work on the machine slows every figure).

Run: ``python bench/probes.py [--datagrams N] [--chunks M] [--duration S] [--probe ground|hil|both]
[--signing] [--keep DIR]`` (``--duration 3 --datagrams 300 --chunks 300`` for a quick check).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import random
import re
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "paper_scenario1.toml"
COUNTERS_ENV = "QUADCOSIM_PROBE_COUNTERS"

SITECUSTOMIZE = r'''
"""bench/probes.py instrumentation: append GroundLink / HilClient counters to $QUADCOSIM_PROBE_COUNTERS at close()."""
import os as _os
import sys as _sys

_out = _os.environ.get("QUADCOSIM_PROBE_COUNTERS")
if _out:
    import importlib.abc as _abc
    import json as _json

    _TARGETS = {"quadcosim.controller.groundstation.link": "GroundLink",
                "quadcosim.controller.autopilot.hil_client": "HilClient"}

    def _counters(obj):
        c = getattr(obj, "counters", None)
        if c is None:
            return None
        if hasattr(c, "as_dict"):
            return c.as_dict()
        if isinstance(c, dict):
            return dict(c)
        return {k: getattr(c, k) for k in dir(c) if not k.startswith("_") and isinstance(getattr(c, k), int)}

    def _record(kind, obj):
        try:
            if getattr(obj, "_probe_recorded", False):
                return
            obj._probe_recorded = True
            if kind == "GroundLink":
                row = {"kind": "ground", "sysid": obj.sysid, "stats": dict(obj.stats),
                       "replays": getattr(getattr(obj, "replay_guard", None), "replays", None)}
            else:
                row = {"kind": "hil", "name": getattr(obj, "name", "?"), "counters": dict(obj.counters),
                       "parser": _counters(getattr(obj, "parser", None))}
            with open(_out, "a", encoding="utf-8") as f:
                f.write(_json.dumps(row) + "\n")
        except Exception as exc:  # the probe must never disturb the run
            try:
                with open(_out, "a", encoding="utf-8") as f:
                    f.write(_json.dumps({"kind": "error", "error": repr(exc)}) + "\n")
            except Exception:
                pass

    def _patch(module, cls_name):
        cls = getattr(module, cls_name, None)
        if cls is None:
            return
        close = cls.close

        def wrapped(self, *a, **k):
            _record(cls_name, self)
            return close(self, *a, **k)

        cls.close = wrapped

    class _Finder(_abc.MetaPathFinder):
        def find_spec(self, name, path, target=None):
            if name not in _TARGETS:
                return None
            for finder in _sys.meta_path:
                if finder is self or not hasattr(finder, "find_spec"):
                    continue
                spec = finder.find_spec(name, path, target)
                if spec is not None:
                    break
            else:
                return None
            loader = spec.loader
            run = loader.exec_module

            def exec_module(module, _run=run, _cls=_TARGETS[name]):
                _run(module)
                _patch(module, _cls)

            loader.exec_module = exec_module
            return spec

    _sys.meta_path.insert(0, _Finder())
'''


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def _scenario(duration: float | None, folder: Path) -> Path:
    if duration is None:
        return SCENARIO
    text = SCENARIO.read_text(encoding="utf-8")
    text = re.sub(r"(?m)^duration = .*$", f"duration = {duration!r}", text)
    path = folder / "paper_scenario1.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _quadcosim() -> list[str]:
    exe = Path(sys.executable).with_name("quadcosim")
    return [str(exe)] if exe.exists() else [sys.executable, "-c", "import sys; from quadcosim.cli import main; sys.exit(main())"]


def _options(offset: int, signing_key: str | None) -> list[str]:
    opts = ["--ground-links", "--port-offset", str(offset), "--no-figures", "--no-progress"]
    if signing_key is not None:
        opts += ["--signing-key", signing_key, "--require-signing"]
    return opts


def _run_folder(out: Path) -> Path | None:
    found = [p for p in out.iterdir() if p.is_dir()] if out.exists() else []
    return found[0] if len(found) == 1 else None


def _cli_run(scenario: Path, out: Path, offset: int, signing_key: str | None, env: dict) -> dict:
    """``quadcosim run`` as a user runs it; rc, wall time, the results folder and its status."""
    cmd = [*_quadcosim(), "run", str(scenario), "--out", str(out), *_options(offset, signing_key)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return {"cmd": cmd, "proc": proc, "t0": t0, "out": out}


def _cli_wait(run: dict) -> dict:
    stdout, stderr = run["proc"].communicate()
    run["wall"] = time.monotonic() - run["t0"]
    run["rc"] = run["proc"].returncode
    run["stdout"], run["stderr"] = stdout, stderr
    run["folder"] = _run_folder(run["out"])
    return _status(run)


def _status(run: dict) -> dict:
    folder = run.get("folder")
    run["status"] = run["flight_wall"] = None
    if folder is not None:
        try:
            run["status"] = json.loads((folder / "metrics.json").read_text())["status"]
        except (OSError, ValueError, KeyError):
            pass
        try:
            run["flight_wall"] = json.loads((folder / "timing.json").read_text())["wall_time_s"]
        except (OSError, ValueError, KeyError):
            pass
    return run


def _compare(a: Path, b: Path) -> tuple[bool, list[str], list[str]]:
    """(telemetry identical, telemetry files compared, other files that differ) of two results folders."""
    import pyarrow.parquet as pq

    ta = sorted(p.name for p in (a / "telemetry").glob("*.parquet"))
    tb = sorted(p.name for p in (b / "telemetry").glob("*.parquet"))
    same = bool(ta) and ta == tb
    for name in ta if same else ():
        fa, fb = a / "telemetry" / name, b / "telemetry" / name
        if not pq.read_table(fa).equals(pq.read_table(fb), check_metadata=True) or fa.read_bytes() != fb.read_bytes():
            same = False
    skip = {"timing.json"}
    files_a = {p.relative_to(a) for p in a.rglob("*") if p.is_file() and p.name not in skip and ".run" not in p.parts}
    files_b = {p.relative_to(b) for p in b.rglob("*") if p.is_file() and p.name not in skip and ".run" not in p.parts}
    differ = sorted(str(p) for p in files_a ^ files_b)
    differ += sorted(str(p) for p in files_a & files_b if (a / p).read_bytes() != (b / p).read_bytes())
    return same, ta, differ


def _read_counters(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def _env(counters: Path, site: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site), *([env["PYTHONPATH"]] if env.get("PYTHONPATH") else [])])
    env[COUNTERS_ENV] = str(counters)
    return env


# --- ground-link datagrams ------------------------------------------------------------------

class Datagrams:
    """Fuzzed ground-link datagrams, each checked against the link's own parsing (see the module docstring)."""

    KINDS = (("random", 30), ("truncated", 18), ("bitflip", 20), ("bad_crc", 14), ("bad_signature", 10),
             ("several", 6), ("oversized", 2))

    def __init__(self, seed: int, signing_key: str | None) -> None:
        from pymavlink.dialects.v20 import common as mavlink
        from quadcosim.controller.groundstation import signing
        from quadcosim.controller.groundstation.link import _reset_parser

        self.m = mavlink
        self.signing = signing
        self.reset = _reset_parser
        self.rng = random.Random(seed)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.signer = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.signer.signing.secret_key = bytes(self.rng.getrandbits(8) for _ in range(32))  # not the run's key
        self.signer.signing.sign_outgoing = True
        self.signer.signing.link_id = 1
        self.signer.signing.timestamp = signing.signing_timestamp()
        self.key = signing_key
        self.check = mavlink.MAVLink(None)  # parses as the link's receiving codec does
        self.check.robust_parsing = True
        if signing_key is not None:
            signing.enable(self.check, signing.parse_key(signing_key), 0)
        self.kinds = [k for k, _ in self.KINDS]
        self.weights = [w for _, w in self.KINDS]
        self.counts = {k: 0 for k in self.kinds}
        self.redrawn = 0

    def _float(self) -> float:
        r = self.rng.random()
        if r < 0.05:
            return self.rng.choice((float("nan"), float("inf"), -float("inf"), 1e38, -1e38))
        return self.rng.uniform(-1e4, 1e4)

    def _message(self):
        m, rng, f = self.m, self.rng, self._float
        target, comp = rng.choice((0, 1, 2, 3, rng.randrange(256))), rng.choice((0, 1, rng.randrange(256)))
        kind = rng.randrange(8)
        if kind == 0:
            return m.MAVLink_heartbeat_message(rng.choice((m.MAV_TYPE_GCS, rng.randrange(256))), rng.randrange(256),
                                               rng.randrange(256), rng.getrandbits(32), rng.randrange(256), 3)
        if kind == 1:
            return m.MAVLink_param_request_list_message(target, comp)
        if kind == 2:
            command = rng.choice((400, 176, 22, 21, 20, 31010, 31011, 31012, 192, 300, rng.randrange(65536)))
            return m.MAVLink_command_long_message(target, comp, command, rng.randrange(256), *(f() for _ in range(7)))
        if kind == 3:
            name = rng.choice((b"MIS_TAKEOFF_ALT", b"FORM_SPACING", b"POS_XY_C1", b"GF_ACTION", bytes(rng.getrandbits(8) for _ in range(16))))
            return m.MAVLink_param_set_message(target, comp, name, f(), rng.randrange(1, 11))
        if kind == 4:
            return m.MAVLink_set_mode_message(target, rng.randrange(256), rng.getrandbits(32))
        if kind == 5:
            return m.MAVLink_manual_control_message(target, *(rng.randrange(-1000, 1001) for _ in range(4)), rng.getrandbits(16))
        if kind == 6:
            return m.MAVLink_set_position_target_local_ned_message(rng.getrandbits(32), target, comp, rng.randrange(256),
                                                                   rng.getrandbits(16), *(f() for _ in range(11)))
        return m.MAVLink_mission_count_message(target, comp, rng.randrange(65536), 0)

    def _frame(self, signed: bool = False) -> bytearray:
        mav = self.signer if signed else self.mav
        buf = bytearray(self._message().pack(mav))
        mav.seq = (mav.seq + 1) % 256
        return buf

    def _bad_crc(self, buf: bytearray) -> bytearray:
        # the CRC sits before the 13 signature bytes of a signed frame
        at = len(buf) - 2 - (13 if buf[2] & 1 else 0)
        x = self.rng.randrange(1, 65536)
        buf[at] ^= x & 0xFF
        buf[at + 1] ^= x >> 8
        return buf

    def _random(self, lo: int = 1, hi: int = 300) -> bytearray:
        rng = self.rng
        buf = bytearray(rng.getrandbits(8) for _ in range(rng.randint(lo, hi)))
        for _ in range(rng.randint(0, 4)):
            buf[rng.randrange(len(buf))] = rng.choice((0xFD, 0xFE))
        return buf

    def _piece(self, kind: str) -> bytearray:
        rng = self.rng
        if kind == "random":
            return self._random()
        if kind == "truncated":
            buf = self._frame(signed=rng.random() < 0.3)
            return buf[:rng.randrange(1, len(buf))]
        if kind == "bitflip":
            buf = self._frame(signed=rng.random() < 0.3)
            for _ in range(rng.randint(1, 8)):
                buf[rng.randrange(len(buf))] ^= 1 << rng.randrange(8)
            return buf
        if kind == "bad_crc":
            return self._bad_crc(self._frame())
        if kind == "bad_signature":
            buf = self._frame(signed=True)
            return buf if self.key is not None else self._bad_crc(buf)
        if kind == "several":
            out = bytearray()
            for _ in range(rng.randint(2, 6)):
                out += self._piece(rng.choice(("random", "truncated", "bitflip", "bad_crc", "bad_signature")))
            return out[:2048]
        return bytearray(rng.getrandbits(8) for _ in range(rng.randint(2049, 65507)))

    def _harmless(self, data: bytes) -> bool:
        """No message comes out of ``data`` that the link would act on."""
        if len(data) > 2048:  # the link drops it unparsed (MAX_PARSED_DATAGRAM)
            return True
        try:
            msgs = self.check.parse_buffer(data) or []
        except self.m.MAVError:
            msgs = []
        self.reset(self.check)
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                continue
            if self.key is None or self.signing.is_trusted(msg, True):
                return False
        return True

    def make(self, n: int) -> list[bytes]:
        out = []
        while len(out) < n:
            kind = self.rng.choices(self.kinds, self.weights)[0]
            data = bytes(self._piece(kind))
            if not data:
                continue
            if not self._harmless(data):
                self.redrawn += 1
                continue
            self.counts[kind] += 1
            out.append(data)
        return out


def _udp_table() -> dict[int, tuple[int, int]]:
    """Local port → (receive queue bytes, drops) of the IPv4 UDP sockets bound on 127.0.0.1."""
    out = {}
    try:
        lines = Path("/proc/net/udp").read_text().splitlines()[1:]
    except OSError:
        return out
    for line in lines:
        f = line.split()
        if len(f) < 13 or not f[1].startswith("0100007F:"):
            continue
        port = int(f[1].split(":")[1], 16)
        rx = int(f[4].split(":")[1], 16)
        out[port] = (rx, int(f[12]))
    return out


class Fuzzer(threading.Thread):
    """Send the datagrams to the ground ports, paced over ``window`` seconds, while they are bound."""

    def __init__(self, datagrams: list[bytes], ports: list[int], window: float, seed: int, out: Path) -> None:
        super().__init__(daemon=True)
        self.datagrams, self.ports, self.window, self.out = datagrams, ports, window, out
        self.rng = random.Random(seed)
        self.sent = self.send_errors = 0
        self.sent_bytes = 0
        self.drops: dict[int, int] = {}
        self.bound_at = self.flying_at = self.started = self.finished = None
        self.note = ""
        self.stop = threading.Event()

    def _sample(self) -> bool:
        table = _udp_table()
        for p in self.ports:
            if p in table:
                self.drops[p] = table[p][1]
        return all(p in table for p in self.ports)

    def _phase(self) -> str | None:
        for status in self.out.glob("*/.run/status.json"):
            try:
                return json.loads(status.read_text()).get("phase")
            except (OSError, ValueError):
                return None
        return None

    def run(self) -> None:
        t0 = time.monotonic()
        while not self._sample():
            if self.stop.is_set() or time.monotonic() - t0 > 120:
                self.note = "the ground ports were never all bound"
                return
            time.sleep(0.01)
        self.bound_at = time.monotonic() - t0
        while self._phase() != "flying":  # the links are read only while the team flies
            if self.stop.is_set() or time.monotonic() - t0 > 120:
                self.note = "the run never said it was flying"
                return
            time.sleep(0.002)
        self.flying_at = time.monotonic() - t0
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
        sock.bind(("127.0.0.1", 0))
        n = len(self.datagrams)
        rate = n / max(self.window, 1e-3)
        start = self.started = time.monotonic()
        next_sample = start
        i = 0
        choice = self.rng.choice
        while i < n:
            now = time.monotonic()
            if now >= next_sample:
                next_sample = now + 0.1
                if not self._sample():
                    self.note = f"the ground ports closed after {i:,} datagrams (the flight ended first)"
                    break
            due = min(n, int((now - start) * rate) + 1)
            while i < due:
                data = self.datagrams[i]
                try:
                    sock.sendto(data, ("127.0.0.1", choice(self.ports)))
                    self.sent += 1
                    self.sent_bytes += len(data)
                except OSError:
                    self.send_errors += 1
                i += 1
            time.sleep(0.001)
        self.finished = time.monotonic()
        time.sleep(0.05)
        self._sample()
        sock.close()


def ground_probe(args, work: Path, site: Path, clean: dict, offset: int) -> bool:
    print(f"\n## 1. ground-link fuzz: {args.datagrams:,} datagrams to the 6 ground-link UDP ports of scenario 1")
    t = time.monotonic()
    gen = Datagrams(args.seed, args.signing_key)
    datagrams = gen.make(args.datagrams)
    gen_s = time.monotonic() - t
    mix = ", ".join(f"{k} {v:,}" for k, v in gen.counts.items())
    print(f"datagrams: {len(datagrams):,} ({sum(map(len, datagrams)) / 1e6:.1f} MB), mix: {mix}; "
          f"{gen.redrawn} drawn again because the link would have acted on a message in them; generated and "
          f"checked in {gen_s:.1f} s")
    from quadcosim.core import ports

    targets = []
    for i in range(3):
        targets += [ports.gcs_local_port(i, offset), ports.offboard_ports(i, offset)[0]]
    window = 0.7 * (clean["flight_wall"] or args.duration_s)
    counters = work / "ground.counters.jsonl"
    print(f"targets: UDP 127.0.0.1:{', '.join(map(str, targets))} (offset {offset}); paced over {window:.1f} s "
          f"(0.7 x the clean run's flight wall time), from the moment all are bound and the team flies "
          f"(.run/status.json phase 'flying')")
    print(f"before: {_load()}")
    run = _cli_run(args.scenario, work / "ground", offset, args.signing_key, _env(counters, site))
    fuzz = Fuzzer(datagrams, targets, window, args.seed + 1, work / "ground")
    fuzz.start()
    run = _cli_wait(run)
    fuzz.stop.set()
    fuzz.join(30)
    print(f"after:  {_load()}")
    return _report_ground(run, clean, fuzz, counters)


def _s(t: float | None) -> str:
    return "never" if t is None else f"{t:.2f} s"


def _report_ground(run: dict, clean: dict, fuzz: Fuzzer, counters: Path) -> bool:
    rows = [r for r in _read_counters(counters) if r.get("kind") == "ground"]
    errors = [r for r in _read_counters(counters) if r.get("kind") == "error"]
    total: dict[str, int] = {}
    for r in rows:
        for k, v in r["stats"].items():
            total[k] = total.get(k, 0) + v
    sending = (fuzz.finished or time.monotonic()) - (fuzz.started or time.monotonic())
    print(f"sent: {fuzz.sent:,} datagrams ({fuzz.sent_bytes / 1e6:.1f} MB) in {sending:.1f} s "
          f"({fuzz.sent / max(sending, 1e-9):,.0f}/s), {fuzz.send_errors} send errors; ports bound "
          f"{_s(fuzz.bound_at)}, the team flying {_s(fuzz.flying_at)} after the run's start (sending began then). "
          f"{fuzz.note}")
    kernel = sum(fuzz.drops.values())
    print(f"kernel: {kernel:,} datagrams dropped by the sockets' full receive buffers before the controller read them "
          f"(/proc/net/udp, last seen while bound)")
    if rows:
        keys = ("datagrams", "garbage", "oversized", "flood_dropped", "received", "not_for_us", "refused_unsigned",
                "handler_errors", "sent", "send_errors")
        print(f"controller's ground links ({len(rows)} vehicles, GroundLink.stats at close, summed): "
              + ", ".join(f"{k} {total.get(k, 0):,}" for k in keys))
        print("  (garbage counts pieces: each BAD_DATA pymavlink gives for a datagram, plus one for a partial frame left at its end)")
        read = total.get("datagrams", 0) + total.get("oversized", 0) + total.get("flood_dropped", 0)
        print(f"  read by the controller: {read:,} = parsed {total.get('datagrams', 0):,} + oversized dropped unparsed "
              f"{total.get('oversized', 0):,} + flood-drained unparsed {total.get('flood_dropped', 0):,}; "
              f"+ kernel drops {kernel:,} = {read + kernel:,} of {fuzz.sent:,} sent")
    else:
        print("controller's ground-link counters: none recorded (the results folder keeps none; the instrumentation wrote none)")
    if errors:
        print(f"instrumentation errors: {errors}")
    return _verdict(run, clean, total.get("handler_errors", 0))


def _verdict(run: dict, clean: dict, caught: int) -> bool:
    failed = run["rc"] != 0 or run["status"] != "done"
    tail = (run.get("stderr") or "").strip().splitlines()[-3:]
    tracebacks = sum(s.count("Traceback") for s in (run.get("stdout") or "", run.get("stderr") or ""))
    lines = (run.get("stdout") or "").strip().splitlines()
    said = [ln for ln in lines if re.search(r"\((done|interrupted|failed)\b", ln)] or lines[-1:] or [""]
    print(f"run: rc {run['rc']}, metrics.json status {run['status']}, said {said[-1]!r}, tracebacks printed {tracebacks}; "
          f"crashes: {int(failed)}; exceptions caught by the link's handlers: {caught}"
          + (f"; last lines: {tail}" if failed else ""))
    same, files, differ = (False, [], []) if run.get("folder") is None or clean.get("folder") is None else \
        _compare(clean["folder"], run["folder"])
    print(f"telemetry identical to the clean run: {'yes' if same else 'NO'} ({len(files)} Parquet files, "
          f"Table.equals with metadata and bytes)")
    print(f"other files that differ from the clean run's (timing.json apart): {', '.join(differ) if differ else 'none'}")
    print(f"wall: probed run {run['wall']:.1f} s (flight {run['flight_wall'] or 0:.1f} s), clean run {clean['wall']:.1f} s "
          f"(flight {clean['flight_wall'] or 0:.1f} s)")
    return not failed and same


# --- HIL-link garbage -----------------------------------------------------------------------

def _chunks(n: int, seed: int) -> list[bytes]:
    """Garbage chunks of 1–200 random bytes with start bytes sown in, none holding a frame the
    project's parser would deliver."""
    from quadcosim.core.link import framing

    rng = random.Random(seed)
    out = []
    while len(out) < n:
        buf = bytearray(rng.getrandbits(8) for _ in range(rng.randint(1, 200)))
        for _ in range(rng.randint(0, 3)):
            buf[rng.randrange(len(buf))] = rng.choice((0xFD, 0xFE))
        if framing.FrameParser().feed(bytes(buf)):
            continue
        out.append(bytes(buf))
    return out


def _tlog_frames(path: Path) -> int:
    """MAVLink frames in a tlog (8-byte stamp, then the frame)."""
    data = path.read_bytes()
    i, n, count = 0, len(data), 0
    while i + 9 < n:
        magic = data[i + 8]
        if magic == 0xFD:
            size = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        elif magic == 0xFE:
            size = 8 + data[i + 9]
        else:
            break
        i += 8 + size
        count += 1
    return count


def _frame_end(buf: bytearray) -> int:
    """Length of the whole MAVLink 2 frame at the start of ``buf`` (0: not complete yet)."""
    if len(buf) < 3:
        return 0
    size = 12 + buf[1] + (13 if buf[2] & 1 else 0)
    return size if len(buf) >= size else 0


def _relay(listeners: list[socket.socket], upstream: list[int], chunks: list[bytes], p: float, seed: int, conn) -> None:
    """Forward each accepted link to its gateway port, garbage inserted before whole frames."""
    rng = random.Random(seed)
    whole, frac = int(p), p - int(p)
    limit = len(chunks)
    stats = {"to_gateway": {"frames": 0, "chunks": 0, "bytes": 0}, "to_controller": {"frames": 0, "chunks": 0, "bytes": 0},
             "unframed_bytes": 0, "links": 0, "error": None}
    k = 0
    poller = select.poll()
    peer: dict[int, socket.socket] = {}
    names: dict[int, str] = {}
    bufs: dict[int, bytearray] = {}
    socks: dict[int, socket.socket] = {}
    pending = {s.fileno(): (s, port) for s, port in zip(listeners, upstream)}
    for fd in pending:
        poller.register(fd, select.POLLIN)
    open_links = 0
    try:
        while pending or open_links:
            for fd, _ev in poller.poll(1000):
                if fd in pending:
                    lst, port = pending.pop(fd)
                    poller.unregister(fd)
                    down, _ = lst.accept()
                    lst.close()
                    deadline = time.monotonic() + 120
                    while True:
                        try:
                            up = socket.create_connection(("127.0.0.1", port), timeout=5)
                            break
                        except OSError:
                            if time.monotonic() > deadline:
                                raise
                            time.sleep(0.01)
                    up.settimeout(None)
                    for s in (down, up):
                        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                        socks[s.fileno()] = s
                        bufs[s.fileno()] = bytearray()
                        poller.register(s.fileno(), select.POLLIN)
                    peer[down.fileno()], peer[up.fileno()] = up, down
                    names[down.fileno()], names[up.fileno()] = "to_gateway", "to_controller"
                    open_links += 1
                    stats["links"] += 1
                    continue
                s = socks.get(fd)
                if s is None:
                    continue
                try:
                    data = s.recv(65536)
                except (ConnectionResetError, OSError):
                    data = b""
                other = peer[fd]
                if not data:
                    poller.unregister(fd)
                    socks.pop(fd)
                    s.close()
                    ofd = other.fileno()
                    if ofd in socks:
                        if bufs[fd]:
                            try:
                                other.sendall(bytes(bufs[fd]))
                            except OSError:
                                pass
                        poller.unregister(ofd)
                        socks.pop(ofd)
                        other.close()
                        open_links -= 1
                    continue
                buf = bufs[fd]
                buf += data
                st = stats[names[fd]]
                out = bytearray()
                while buf:
                    if buf[0] != 0xFD:  # not expected on a clean link: forwarded as it is
                        j = buf.find(0xFD)
                        j = len(buf) if j < 0 else j
                        out += buf[:j]
                        stats["unframed_bytes"] += j
                        del buf[:j]
                        continue
                    size = _frame_end(buf)
                    if not size:
                        break
                    for _ in range(min(limit - k, whole + (1 if rng.random() < frac else 0))):
                        c = chunks[k]
                        k += 1
                        out += c
                        st["chunks"] += 1
                        st["bytes"] += len(c)
                    out += buf[:size]
                    del buf[:size]
                    st["frames"] += 1
                if out:
                    try:
                        other.sendall(bytes(out))
                    except OSError:
                        pass
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        stats["error"] = repr(exc)
    conn.send(stats)


def hil_probe(args, work: Path, site: Path, clean: dict, offset: int) -> bool:
    from quadcosim.core import ports
    from quadcosim.core.schema import replace

    from quadcosim.flight import runner

    print(f"\n## 2. HIL-link garbage: {args.chunks:,} garbage chunks inserted between whole frames of the 3 HIL links, "
          "both directions")
    print("setup: the real run (quadcosim.flight.runner.run_scenario in this process, the options above), its gateway "
          "moved to another port offset; a relay process listens where the controller connects and forwards each "
          "vehicle's TCP link to the gateway, inserting the chunks")
    frames = sum(_tlog_frames(p) for p in (clean["folder"] / "mavlink").glob("*.tlog") if not p.name.endswith(".gcs.tlog"))
    p = 1.02 * args.chunks / max(1, frames)  # a little more than the mean; the relay stops at M
    t = time.monotonic()
    chunks = _chunks(args.chunks, args.seed + 2)
    print(f"chunks: {len(chunks):,} distinct ({sum(map(len, chunks)) / 1e6:.1f} MB), 1-200 random bytes with 0xFD/0xFE "
          f"sown in, none holding a frame (checked with core/link/framing.FrameParser), made in "
          f"{time.monotonic() - t:.1f} s; the clean run's HIL tlogs hold {frames:,} frames: before each frame "
          f"{int(p)} chunk(s) + 1 more with probability {p - int(p):.3f} (1.02 x M / frames), until M are in")
    gw_offset = None
    mine = {port for _kind, port in ports.run_ports(3, offset)}
    for _ in range(50):
        cand = ports.free_offset(3)
        if not mine & {ports.hil_port(i, cand) for i in range(3)}:
            gw_offset = cand
            break
    listeners = []
    for i in range(3):
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", ports.hil_port(i, offset)))
        s.listen(4)
        listeners.append(s)
    upstream = [ports.hil_port(i, gw_offset) for i in range(3)]
    print(f"ports: controller -> relay TCP {', '.join(str(ports.hil_port(i, offset)) for i in range(3))} "
          f"(offset {offset}) -> gateway TCP {', '.join(map(str, upstream))} (offset {gw_offset})")
    ctx = mp.get_context("fork")
    mine_end, theirs = ctx.Pipe()
    relay = ctx.Process(target=_relay, args=(listeners, upstream, chunks, p, args.seed + 3, theirs), daemon=True)
    counters = work / "hil.counters.jsonl"
    saved = work / "hil.run"
    original_configs, original_finish = runner.gateway_configs, runner._finish

    def gateway_configs(*a, **k):
        return [replace(cfg, port_offset=gw_offset) for cfg in original_configs(*a, **k)]

    def finish(flight, *a, **k):
        saved.mkdir(exist_ok=True)
        for f in flight.work.glob("*"):
            if f.is_file() and (f.suffix in (".log", ".json")):
                shutil.copy(f, saved / f.name)
        return original_finish(flight, *a, **k)

    from quadcosim.controller.groundstation.hook import (
        REQUIRE_SIGNING_ENV,
        SIGNING_KEY_ENV,
    )

    env_saved = {k: os.environ.get(k) for k in ("PYTHONPATH", COUNTERS_ENV, SIGNING_KEY_ENV, REQUIRE_SIGNING_ENV)}
    env = _env(counters, site)
    os.environ["PYTHONPATH"], os.environ[COUNTERS_ENV] = env["PYTHONPATH"], env[COUNTERS_ENV]
    if args.signing_key is not None:  # what `quadcosim run --signing-key K --require-signing` sets
        os.environ[SIGNING_KEY_ENV], os.environ[REQUIRE_SIGNING_ENV] = args.signing_key, "1"
    runner.gateway_configs, runner._finish = gateway_configs, finish
    print(f"before: {_load()}")
    out = work / "hil"
    run = {"out": out, "rc": None, "stdout": "", "stderr": ""}
    relay.start()
    for s in listeners:
        s.close()  # the relay holds them
    t0 = time.monotonic()
    try:
        result = runner.run_scenario(args.scenario, out, port_offset=offset, progress=False, ground_links=True,
                                     figures=False)
        run["rc"] = 0 if result.status == "done" else 130
        run["stdout"] = f"run_scenario returned status {result.status!r}"
    except Exception as exc:  # noqa: BLE001 - the probe reports it
        run["rc"] = 3
        run["stderr"] = f"{type(exc).__name__}: {exc}"
    finally:
        run["wall"] = time.monotonic() - t0
        runner.gateway_configs, runner._finish = original_configs, original_finish
        for k, v in env_saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    stats = mine_end.recv() if mine_end.poll(30) else {"error": "the relay sent no counts"}
    relay.join(10)
    if relay.is_alive():
        relay.kill()
    print(f"after:  {_load()}")
    run["folder"] = _run_folder(out)
    _status(run)
    g, c = stats.get("to_gateway", {}), stats.get("to_controller", {})
    inserted = g.get("chunks", 0) + c.get("chunks", 0)
    print(f"inserted: {inserted:,} chunks ({(g.get('bytes', 0) + c.get('bytes', 0)) / 1e6:.1f} MB): "
          f"{c.get('chunks', 0):,} among {c.get('frames', 0):,} frames gateway -> controller, {g.get('chunks', 0):,} among "
          f"{g.get('frames', 0):,} frames controller -> gateway; {stats.get('links', 0)} links relayed; "
          f"{stats.get('unframed_bytes', 0)} bytes not in frames; relay error: {stats.get('error')}")
    try:
        summary = json.loads((saved / "gateway0.summary.json").read_text())
        parser: dict[str, int] = {}
        for v in summary["vehicles"]:
            for key, val in v["parser"].items():
                parser[key] = parser.get(key, 0) + val
        print("gateway's parsers (gateway0.summary.json, 3 vehicles summed): " + ", ".join(f"{k} {v:,}" for k, v in parser.items()))
        extra: dict[str, int] = {}
        for v in summary["vehicles"]:
            for key, val in v["counters"].items():
                if isinstance(val, int):
                    extra[key] = extra.get(key, 0) + val
        print("gateway's counters (summed): " + ", ".join(f"{k} {v:,}" for k, v in extra.items()))
    except (OSError, ValueError, KeyError) as exc:
        print(f"gateway's parser counters: not found ({exc})")
    rows = [r for r in _read_counters(counters) if r.get("kind") == "hil"]
    if rows:
        parser = {}
        client = {}
        for r in rows:
            for key, val in (r.get("parser") or {}).items():
                parser[key] = parser.get(key, 0) + val
            for key, val in r["counters"].items():
                if isinstance(val, int):
                    client[key] = client.get(key, 0) + val
        print(f"controller's HIL parsers ({len(rows)} clients, at close, summed): " + ", ".join(f"{k} {v:,}" for k, v in parser.items()))
        print("controller's HIL clients (summed): " + ", ".join(f"{k} {v:,}" for k, v in client.items()))
    else:
        print("controller's HIL counters: none recorded")
    ground = [r for r in _read_counters(counters) if r.get("kind") == "ground"]
    caught = sum(r["stats"].get("handler_errors", 0) for r in ground)
    return _verdict(run, clean, caught)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datagrams", type=int, default=120_000, help="ground-link datagrams (default 120,000)")
    ap.add_argument("--chunks", type=int, default=110_000, help="HIL garbage chunks over the flight (default 110,000)")
    ap.add_argument("--duration", type=float, default=None, help="flight length [s] (default: the scenario's, 60 s)")
    ap.add_argument("--probe", choices=("ground", "hil", "both"), default="both")
    ap.add_argument("--signing", action="store_true",
                    help="fly every run with --signing-key K --require-signing; wrongly signed frames keep a good CRC")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--keep", default=None, metavar="DIR", help="keep the results folders there (default: a temporary folder)")
    args = ap.parse_args(argv)
    args.signing_key = f"probe-{args.seed}-key" if args.signing else None
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="probes-"))
    work.mkdir(parents=True, exist_ok=True)
    site = work / "site"
    site.mkdir(exist_ok=True)
    (site / "sitecustomize.py").write_text(SITECUSTOMIZE, encoding="utf-8")
    from quadcosim.core.ports import free_offset
    from quadcosim.fmu.build import ensure_fmu

    ensure_fmu()
    args.scenario = _scenario(args.duration, work)
    args.duration_s = args.duration or 60.0
    offset = free_offset(3)
    opts = " ".join(_options(offset, args.signing_key))
    print(f"# bench/probes.py — {time.strftime('%Y-%m-%d %H:%M:%S')} — {sys.platform}, {os.cpu_count()} CPU(s); "
          f"scenario 1 ({args.scenario.name}, {args.duration_s:g} s, 3 vehicles, lockstep); options: {opts}")
    print(f"command: {' '.join([sys.executable, *sys.argv]) if argv is None else argv}")
    print(f"\n## clean run: quadcosim run {args.scenario} {opts}")
    print(f"before: {_load()}")
    clean = _cli_wait(_cli_run(args.scenario, work / "clean", offset, args.signing_key,
                               _env(work / "clean.counters.jsonl", site)))
    print(f"after:  {_load()}")
    print(f"rc {clean['rc']}, status {clean['status']}, wall {clean['wall']:.1f} s (flight {clean['flight_wall'] or 0:.1f} s)")
    base = [r for r in _read_counters(work / "clean.counters.jsonl") if r.get("kind") == "ground"]
    if base:
        keys = ("datagrams", "garbage", "oversized", "flood_dropped", "received", "handler_errors")
        print("its ground links (summed): " + ", ".join(f"{k} {sum(r['stats'].get(k, 0) for r in base):,}" for k in keys))
    if clean["rc"] != 0 or clean["folder"] is None:
        print(f"the clean run failed: {clean['stderr'][-2000:]}")
        return 1
    ok = True
    if args.probe in ("ground", "both"):
        ok &= ground_probe(args, work, site, clean, offset)
    if args.probe in ("hil", "both"):
        ok &= hil_probe(args, work, site, clean, offset)
    print(f"\nverdict: {'every probed run ended done, rc 0, telemetry identical' if ok else 'A PROBE FOUND A DIFFERENCE OR A FAILURE'}")
    if args.keep:
        print(f"results kept in {work}")
    else:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
