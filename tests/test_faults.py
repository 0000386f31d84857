"""fjr_rt.faults: the fault-injecting bus on a python-can ``virtual`` bus pair."""
from __future__ import annotations

import time
import uuid

import can
import pytest

from fjr_rt.config import ConfigError
from fjr_rt.faults import FaultInjectingBus, parse_fault_spec
from fjr_rt.protocol import FB_ENC1, FrameStatus, Protocol, Receiver


@pytest.fixture()
def pair():
    channel = f"faults-{uuid.uuid4().hex}"
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


def frames(n: int, fid: int = 0x100):
    return [can.Message(arbitration_id=fid, data=bytes([i & 0xFF, i >> 8, 0, 0, 0, 0, 0, 0]),
                        is_extended_id=False) for i in range(n)]


def drain(bus: can.BusABC, timeout: float = 0.05) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout)) is not None:
        out.append(m)
    return out


def index(m: can.Message) -> int:
    return m.data[0] | m.data[1] << 8


# -- spec --------------------------------------------------------------------------
def test_parse_defaults_and_directions():
    s = parse_fault_spec("drop=0.05,dir=tx,seed=3")
    assert s.tx.drop == 0.05 and s.rx.drop == 0.0 and s.seed == 3
    s = parse_fault_spec("drop=0.1,rx.corrupt=0.5,bits=rand,silence=1.5:0.25")
    assert s.tx.drop == s.rx.drop == 0.1 and s.rx.corrupt == 0.5 and s.tx.corrupt == 0.0
    assert s.bits == 0 and s.silence == (1.5, 0.25)
    assert not parse_fault_spec("").active


@pytest.mark.parametrize("spec, key", [
    ("drop=2", "drop"), ("drop=x", "drop"), ("drop=nan", "drop"), ("frobnicate=1", "frobnicate"),
    ("dir=up", "dir"), ("bits=0", "bits"), ("silence=1", "silence"), ("silence=1:-1", "silence"),
    ("up.drop=0.1", "up.drop"), ("seed=-1", "seed"), ("tx.seed=1", "tx.seed"), ("drop", "drop"),
    ("delay_ms=-3", "delay_ms"),
])
def test_parse_errors_name_the_key(spec, key):
    with pytest.raises(ConfigError) as exc:
        parse_fault_spec(spec)
    msg = str(exc.value)
    assert "\n" not in msg and f"--fault {key}" in msg


# -- behaviour ---------------------------------------------------------------------
def test_off_passes_everything_in_order(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "")
    for m in frames(50):
        fa.send(m)
    got = drain(b)
    assert [index(m) for m in got] == list(range(50))
    assert fa.stats()["tx"]["frames"] == 50 and fa.stats()["tx"]["injected"] == 0
    assert fa.echoes_own_frames is False  # the virtual bus does not loop frames back


def test_drop_rate_and_seed_reproducible(pair):
    a, b = pair
    kept, wrappers = [], []  # keep the wrappers alive: a collected wrapper shuts its bus down
    for _ in range(2):
        fa = FaultInjectingBus(a, "drop=0.2,dir=tx,seed=7")
        wrappers.append(fa)
        for m in frames(2000):
            fa.send(m)
        got = drain(b, 0.02)
        kept.append([index(m) for m in got])
        assert fa.stats()["tx"]["dropped"] == 2000 - len(got)
    assert kept[0] == kept[1]
    assert 0.15 < 1 - len(kept[0]) / 2000 < 0.25


def test_rx_direction_only(pair):
    a, b = pair
    fb = FaultInjectingBus(b, "drop=1,dir=rx")
    fb.send(frames(1)[0])  # tx untouched
    assert a.recv(0.1) is not None
    for m in frames(10):
        a.send(m)
    assert drain(fb, 0.02) == []
    assert fb.stats()["rx"]["dropped"] == 10 and fb.stats()["tx"]["dropped"] == 0


def test_duplicate(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "dup=1")
    for m in frames(5):
        fa.send(m)
    assert [index(m) for m in drain(b)] == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4]
    assert fa.stats()["tx"]["duplicated"] == 5


def test_reorder_swaps_with_next(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "reorder=1")
    for m in frames(4):
        fa.send(m)
    got = [index(m) for m in drain(b, 0.01)]
    assert got[:4] == [1, 0, 3, 2] or got[:2] == [1, 0]
    fa.recv(0.05)  # a held frame is released after hold_ms even without a next frame
    assert sorted(got + [index(m) for m in drain(b, 0.05)]) == [0, 1, 2, 3]


def test_delay_holds_then_releases(pair):
    a, b = pair
    fb = FaultInjectingBus(b, "delay=1,delay_ms=30,dir=rx")
    t0 = time.monotonic()
    a.send(frames(1)[0])
    m = fb.recv(1.0)
    assert m is not None and time.monotonic() - t0 >= 0.029
    assert fb.stats()["rx"]["delayed"] == 1


def test_delayed_tx_released_from_recv(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "delay=1,delay_ms=20,dir=tx")
    fa.send(frames(1)[0])
    assert b.recv(0) is None
    assert fa.recv(0.05) is None  # the wrapped process sleeps in recv: the frame goes out
    assert b.recv(0.5) is not None


def test_corrupt_flips_exactly_k_bits(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "corrupt=1,bits=3,seed=1")
    sent = frames(200)
    for m in sent:
        fa.send(m)
    got = drain(b)
    assert len(got) == 200
    for s, g in zip(sent, got):
        diff = int.from_bytes(s.data, "little") ^ int.from_bytes(g.data, "little")
        assert bin(diff).count("1") == 3
    assert fa.stats()["tx"]["corrupted"] == 200


def test_extra_corrupted_copies_and_receiver_rejects(pair):
    a, b = pair
    proto = Protocol()
    rx = Receiver(proto, names=[FB_ENC1])
    fb = FaultInjectingBus(b, "extra=3,bits=1,dir=rx,seed=2")
    enc = proto.encoder(FB_ENC1)
    fid = proto.frame_id(FB_ENC1)
    for i in range(100):
        a.send(can.Message(arbitration_id=fid, data=enc(0.01 * i, 0.02 * i), is_extended_id=False))
    got = drain(fb)
    assert len(got) == 400 and fb.stats()["rx"]["extra_corrupted"] == 300
    status = [rx.receive_tuple(m)[2] for m in got]
    # single-bit errors: the CRC-8 catches every one; every original passes
    assert status.count(FrameStatus.ERROR) == 300
    assert status.count(FrameStatus.OK) == 100


def test_silence_window(pair):
    a, b = pair
    before = FaultInjectingBus(a, "silence=60:1")  # window far ahead: everything passes
    before.send(frames(1)[0])
    assert b.recv(0.5) is not None
    fa = FaultInjectingBus(a, "silence=0:1")  # from the first frame sent, for 1 s
    fa.send(frames(1)[0])  # t0, inside the window: not sent
    b.send(frames(1)[0])
    assert fa.recv(0.01) is None  # inside the window: discarded
    time.sleep(1.1)  # only a lower bound matters: any overshoot is still after the window
    fa.send(frames(1)[0])
    got = drain(b)
    assert len(got) == 1
    st = fa.stats()
    assert st["tx"]["silenced"] == 1 and st["rx"]["silenced"] == 1
    assert st["silence"]["end_wall"] - st["silence"]["start_wall"] == pytest.approx(1.0)


def test_echoes_pass_untouched():
    class Echo(can.BusABC):
        echoes_own_frames = True

        def __init__(self):
            self.q = []
            super().__init__(channel="echo")

        def send(self, msg, timeout=None):
            self.q.append(msg)

        def _recv_internal(self, timeout):
            return (self.q.pop(0) if self.q else None), False

    fe = FaultInjectingBus(Echo(), "drop=1,dir=rx")
    assert fe.echoes_own_frames is True
    fe.send(frames(1)[0])
    assert fe.recv(0) is not None  # our own echo, not dropped
    assert fe.stats()["rx"]["frames"] == 0
    fe.shutdown()


def test_shutdown_sends_held_frames_and_closes(pair):
    a, b = pair
    fa = FaultInjectingBus(a, "delay=1,delay_ms=1000,dir=tx")
    fa.send(frames(1)[0])
    fa.shutdown()
    assert b.recv(0.1) is not None
    fa.shutdown()  # twice is fine
