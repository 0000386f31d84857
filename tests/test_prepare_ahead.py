"""Real-time work prepared ahead (bus.prepare_ahead): the emulator's step when its command
arrives (EmulatorNode._prepare_step), the controller's step when its feedback set completes
(ControllerNode._prepare_control). Sent at the deadline only when the inputs are unchanged,
and then the very state and frames the cycle computes itself, bit for bit. Two nodes of a role
in this process, fed the same frames: one prepares ahead, the other computes at its deadline."""
from __future__ import annotations

import itertools

import can
import numpy as np
import pytest

from fjr_rt.controller import initial_state
from fjr_rt.config import load_config
from fjr_rt.protocol import CMD, FB_DRIVE, FB_ENC1, FB_ENC2, NO_SEQ
from fjr_rt.protocol.e2e import session_crc_seed
from fjr_rt.runtime.controller_node import TRACE_COLUMNS as CONTROLLER_COLUMNS
from fjr_rt.runtime.controller_node import ControllerNode
from fjr_rt.runtime.emulator_node import TRACE_COLUMNS, EmulatorNode
from fjr_rt.runtime.options import runtime_options
from fjr_rt.runtime.recorder import RunRecorder

_channels = itertools.count()
KEY = bytes(range(32))


CONTROLLER_NONCE, EMULATOR_NONCE = 0x0BADF00D, 0x1234ABCD


def _bound(node_class, columns, tmp_path, name: str, auth: bool, **kw):
    """A real-time node of ``node_class`` on its own virtual bus, its session bound (the nonces
    above), the frames it sends captured in ``node.sent_frames`` as they would go on the bus."""
    cfg = load_config(case=1)
    bus = can.Bus(interface="virtual", channel=f"ahead-{next(_channels)}", receive_own_messages=False)
    rec = RunRecorder(tmp_path / name, columns, writer_thread=False)
    node = node_class(bus, rec, cfg, runtime_options(cfg), "realtime", **kw)
    node.nonce = EMULATOR_NONCE if node_class is EmulatorNode else CONTROLLER_NONCE
    if auth:
        node.enable_auth(KEY)
    node.bind_session(CONTROLLER_NONCE, EMULATOR_NONCE)
    node.sent_frames = []

    def transmit(name, fid, data):
        node.sent_frames.append((name, bytes(data)))
        return True

    node._transmit = transmit
    node._deadline = float("inf")
    return node


def _node(tmp_path, name: str, ahead: bool, auth: bool) -> EmulatorNode:
    node = _bound(EmulatorNode, TRACE_COLUMNS, tmp_path, name, auth)
    node._rt = (node.ts, node.substeps, 1) if ahead else None  # as _run_realtime sets it while operational
    return node


@pytest.fixture(params=[False, True], ids=["e2e", "authenticated"])
def pair(request, tmp_path):
    a = _node(tmp_path, "ahead", True, request.param)
    b = _node(tmp_path, "inline", False, request.param)
    yield a, b
    for n in (a, b):
        n.rec.close()
        n.bus.shutdown()


def _command(node: EmulatorNode, u1: float, u2: float, seq: int, enable: int = 1, t: float = 0.0) -> None:
    values = [0] * len(node._order[CMD])
    i1, i2, e1, e2, iseq = node._i_cmd
    values[i1], values[i2], values[e1], values[e2], values[iseq] = u1, u2, enable, enable, seq
    node.handle(CMD, tuple(values), t)


def _step(node: EmulatorNode, step: int, t_wall: float = 0.0, watchdog: float = 1.0) -> int:
    node.cycle_begin()
    step, ok = node._realtime_step(step, node.ts, node.substeps, 1, t_wall, watchdog, publish=True)
    assert ok
    return step


def _same(a: EmulatorNode, b: EmulatorNode) -> None:
    assert a.x.tobytes() == b.x.tobytes()  # bit for bit
    assert a.sent_frames == b.sent_frames
    assert (a.steps_done, a.t_sim, a.applied_seq, a.enabled, a.latched) == \
           (b.steps_done, b.t_sim, b.applied_seq, b.enabled, b.latched)


def test_a_prepared_step_sends_the_frames_and_state_the_cycle_computes(pair):
    a, b = pair
    rng = np.random.default_rng(7)
    step = 0
    for k in range(40):
        u1, u2 = (float(v) for v in np.round(rng.uniform(-20, 20, 2), 3))
        for n in (a, b):
            _command(n, u1, u2, k)
        assert a._prepared is not None and b._prepared is None
        step = _step(a, step)
        assert a.ahead_time > 0.0  # the prepared step was the one sent
        _step(b, step - 1)
        assert b.ahead_time == 0.0
        _same(a, b)
    names = [name for name, _ in a.sent_frames]
    assert names == [FB_ENC1, FB_ENC2, FB_DRIVE] * 40
    assert not np.array_equal(a.x, load_config(case=1).plant.x0())  # the plant moved


def test_a_step_whose_inputs_changed_is_computed_at_its_deadline(pair):
    """After the preparation: a second command, the watchdog latching at the deadline, a disable,
    another session: each time the deadline's step is computed anew, as the other node's."""
    a, b = pair
    step = 0
    for n in (a, b):
        _command(n, 5.0, -3.0, 0)
    step = _step(a, step)
    _step(b, step - 1)
    _same(a, b)
    # a newer command after the preparation: prepared again, from the newer one
    for n in (a, b):
        _command(n, 6.0, -2.0, 1)
        _command(n, 7.0, -1.0, 2)
    step = _step(a, step)
    assert a.ahead_time > 0.0
    _step(b, step - 1)
    _same(a, b)
    # the watchdog latches at the deadline: 0 V, not the prepared voltage
    for n in (a, b):
        _command(n, 8.0, 8.0, 3)
    step = _step(a, step, t_wall=10.0)
    assert a.ahead_time == 0.0 and a.latched
    _step(b, step - 1, t_wall=10.0)
    _same(a, b)
    assert a.sent_frames[-1][0] == FB_DRIVE


def test_a_command_handled_after_the_deadline_makes_the_preparation_stale(pair):
    """A second command drained at the deadline (no preparation then) leaves the one prepared
    from the first: the voltage and sequence in the inputs tell them apart."""
    a, b = pair
    for n in (a, b):
        _command(n, 3.0, -3.0, 0)
    assert a._prepared is not None
    a._deadline = float("-inf")  # the deadline has passed: pump drains, nothing is prepared
    for n in (a, b):
        _command(n, -9.0, 9.0, 1)
    step = _step(a, 0)
    assert a.ahead_time == 0.0 and a.applied_seq == 1
    _step(b, step - 1)
    _same(a, b)


def test_a_prepared_frame_is_stale_when_its_counter_or_session_moved(pair):
    a, b = pair
    step = 0
    for n in (a, b):
        _command(n, 1.0, 2.0, 0)
        n.send_values(FB_ENC1, 0.1, 0.2)  # another FB_ENC1 after the preparation
    step = _step(a, step)
    _step(b, step - 1)
    _same(a, b)
    assert a._prepared is None
    for n in (a, b):
        _command(n, 1.5, 2.5, 1)
        n.bind_session(0x0DDBA11, EMULATOR_NONCE)  # another session's CRC seeds and freshness
    step = _step(a, step)
    _step(b, step - 1)
    _same(a, b)


def test_send_prepared_refuses_stale_frames_and_sends_nothing(pair):
    a, _b = pair
    frames = (a.prepare_values(FB_ENC1, 0.1, 0.2), a.prepare_values(FB_ENC2, 0.3, 0.4))
    a.send_values(FB_ENC2, 0.3, 0.4)
    assert a.send_prepared(frames) is None and [n for n, _ in a.sent_frames] == [FB_ENC2]
    frames = (a.prepare_values(FB_ENC1, 0.1, 0.2),)
    assert a.send_prepared(frames) is True
    assert a.sent_frames[-1] == (FB_ENC1, frames[0][2])
    assert a.send_prepared(frames) is None  # sent once only: its counter has moved


def test_the_drive_frame_of_a_disabled_drive_carries_no_sequence(pair):
    a, b = pair
    for n in (a, b):
        _command(n, 4.0, 4.0, 5, enable=0)
    step = _step(a, 0)
    assert a.ahead_time > 0.0
    _step(b, step - 1)
    _same(a, b)
    codec = a.proto.codecs[FB_DRIVE]
    decode = codec.with_seed(session_crc_seed(codec.data_id, CONTROLLER_NONCE, EMULATOR_NONCE))[1]
    err, _c, values = decode(a.sent_frames[-1][1][:8])
    assert err == 0 and values[codec.signal_names.index("cmd_seq_echo")] == NO_SEQ


# -- the controller ---------------------------------------------------------------------
def _controller(tmp_path, name: str, auth: bool) -> ControllerNode:
    node = _bound(ControllerNode, CONTROLLER_COLUMNS, tmp_path, name, auth, duration=1.0)
    node.rows = []
    node.rec.row = lambda values: node.rows.append(tuple(values[:2]) + tuple(values[3:-3]))  # not the times
    return node


@pytest.fixture(params=[False, True], ids=["e2e", "authenticated"])
def controllers(request, tmp_path):
    a = _controller(tmp_path, "ahead", request.param)
    b = _controller(tmp_path, "inline", request.param)
    yield a, b
    for n in (a, b):
        n.rec.close()
        n.bus.shutdown()


def _feedback_set(node: ControllerNode, k: int, theta, theta_m, ia, seq: int, fault: int = 0) -> None:
    for name, vals in ((FB_ENC1, (theta[0], theta_m[0])), (FB_ENC2, (theta[1], theta_m[1])),
                       (FB_DRIVE, (ia[0], ia[1], 1, 0, fault, 1, 0, fault, seq))):
        node.handle(name, vals, 0.0)


def _same_controller(a: ControllerNode, b: ControllerNode) -> None:
    for attr in ("st", "u", "u_bus", "diag", "theta_d"):
        assert getattr(a, attr).tobytes() == getattr(b, attr).tobytes(), attr
    assert a.sent_frames == b.sent_frames
    assert a.rows == b.rows


def test_a_prepared_controller_step_is_the_step_the_cycle_computes(controllers):
    a, b = controllers
    rng = np.random.default_rng(11)
    for k in range(60):
        theta, theta_m = rng.uniform(-0.5, 1.5, 2), rng.uniform(-0.5, 1.5, 2)
        ia = rng.uniform(-3, 3, 2)
        a._next_k = k  # as _run_realtime sets it before each deadline
        for n in (a, b):
            _feedback_set(n, k, theta, theta_m, ia, (k - 1) % 16384 if k else NO_SEQ)
        assert a._prepared is not None and b._prepared is None
        for n in (a, b):
            n.control(k, 0.0, 0.0)
        assert a.ahead_time > 0.0 and b.ahead_time == 0.0
        _same_controller(a, b)
    assert len(a.sent_frames) == 60 and np.any(a.st != initial_state())


def test_a_controller_step_whose_inputs_changed_is_computed_at_its_deadline(controllers):
    """A newer feedback set (prepared again), a re-enable decided at the deadline, a stale
    command counter: each time the same command as the node that prepares nothing."""
    a, b = controllers
    a._next_k = 0
    for n in (a, b):
        _feedback_set(n, 0, (0.1, 0.2), (0.1, 0.2), (0.0, 0.0), NO_SEQ)
        _feedback_set(n, 0, (0.2, 0.3), (0.2, 0.3), (0.5, 0.5), NO_SEQ)
        n.control(0, 0.0, 0.0)
    assert a.ahead_time > 0.0
    _same_controller(a, b)
    a._next_k = 1
    for n in (a, b):
        _feedback_set(n, 1, (0.3, 0.3), (0.3, 0.3), (0.1, 0.1), 0)
        n.reenable_pending = True  # the deadline's drive-fault branch, after the preparation
        n.control(1, 0.0, 0.0)
    assert a.ahead_time == 0.0
    _same_controller(a, b)
    a._next_k = 2
    for n in (a, b):
        _feedback_set(n, 2, (0.4, 0.3), (0.4, 0.3), (0.1, 0.2), 1)
        n.send_values(CMD, 0.0, 0.0, 0, 0, NO_SEQ)  # another command after the preparation
        n.control(2, 0.0, 0.0)
    _same_controller(a, b)
