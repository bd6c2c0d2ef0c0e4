"""Estimate protocol and TCP transport: round trips, and every kind of bad peer is a dropout."""

from __future__ import annotations

import contextlib
import json
import socket
import struct
import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vlink.runtime.protocol import (
    MAX_PAYLOAD_BYTES,
    BallMsg,
    EstimateMsg,
    FrameReader,
    ObstacleMsg,
    ProtocolError,
    SceneMsg,
    decode,
    encode,
)
from vlink.runtime.transport import EstimateClient, EstimateServer, check_loopback

finite = st.floats(-10, 10, allow_nan=False)


def _wait(pred, timeout=10.0):
    """Poll ``pred`` until it holds; the timeout only ends a wait for what never comes."""
    deadline = time.monotonic() + timeout
    while not pred() and time.monotonic() < deadline:
        time.sleep(0.01)
    return pred()


def _est(seq: int, stamp: float, n: int = 1) -> EstimateMsg:
    obs = tuple(
        ObstacleMsg((0.6 + i, 0.1, 0.05), 0.05, 0.004, "blue_ball", 0.9, i, stamp) for i in range(n)
    )
    return EstimateMsg(seq, stamp + 0.03, stamp, obs)


@settings(max_examples=60, deadline=None)
@given(
    seq=st.integers(0, 2**40),
    stamp=finite,
    centers=st.lists(st.tuples(finite, finite, finite), max_size=5),
    radius=st.floats(1e-3, 1.0),
    score=st.floats(0, 1),
    velocity=st.tuples(finite, finite, finite),
)
def test_estimate_round_trip(seq, stamp, centers, radius, score, velocity):
    obs = tuple(
        ObstacleMsg(c, radius, 0.01, "blue_ball", score, i, stamp, velocity)
        for i, c in enumerate(centers)
    )
    msg = EstimateMsg(seq, stamp, stamp, obs, episode=seq % 7)
    frame = encode(msg)
    (n,) = struct.unpack(">I", frame[:4])
    assert n == len(frame) - 4
    assert decode(frame[4:]) == msg


def test_scene_round_trip_and_split_frames():
    scene = SceneMsg(
        3, 0.1, tuple(float(i) for i in range(7)), (BallMsg("red_ball", (1, 2, 3), 0.04),)
    )
    stream = encode(scene) + encode(_est(4, 0.2))
    reader = FrameReader()
    got = []
    for i in range(len(stream)):  # one byte at a time: partial frames wait
        got += reader.feed(stream[i : i + 1])
    assert [decode(p) for p in got] == [scene, _est(4, 0.2)]
    assert reader.pending == 0


_GOOD = {
    "v": 1, "type": "estimate", "seq": 0, "episode": 0, "stamp_s": 0.0, "frame_stamp_s": 0.0,
    "obstacles": [{"center_world": [1, 2, 3], "radius": 0.05, "sigma": 0.0, "class": "b",
                   "score": 1.0, "track_id": 0, "last_seen_s": 0.0}],
}  # fmt: skip


def _bad(**change) -> bytes:
    """The valid payload with fields changed (None removes one); obstacle fields as ``o_*``."""
    obj = json.loads(json.dumps(_GOOD))
    for k, v in change.items():
        d, k = (obj["obstacles"][0], k[2:]) if k.startswith("o_") else (obj, k)
        if v is None:
            d.pop(k)
        else:
            d[k] = v
    return json.dumps(obj).encode()


def test_the_valid_payload_decodes():
    assert isinstance(decode(_bad()), EstimateMsg)
    # velocity_world is optional: a sender without it (the static tracker's peer) means rest
    assert decode(_bad()).obstacles[0].velocity_world == (0.0, 0.0, 0.0)
    got = decode(_bad(o_velocity_world=[0.2, -0.1, 0]))
    assert got.obstacles[0].velocity_world == (0.2, -0.1, 0.0)


@pytest.mark.parametrize(
    "payload",
    [
        b"\xff\xfe",  # not UTF-8
        b"{not json",
        b"[1, 2]",
        _bad(v=2),
        _bad(type="nope"),
        _bad(seq=-1),
        _bad(seq=True),
        _bad(episode=None),
        _bad(stamp_s="0"),
        _bad(frame_stamp_s=None),
        _bad().replace(b'"stamp_s": 0.0', b'"stamp_s": NaN'),
        _bad(obstacles=5),
        _bad(obstacles=[1]),
        _bad(o_center_world=[1, 2]),
        _bad(o_center_world=[1, 2, "3"]),
        _bad(o_radius=-1),
        _bad(o_score=1.5),
        _bad(o_sigma=-0.1),
        _bad(o_class=""),
        _bad(o_track_id=1.5),
        _bad(o_last_seen_s=None),
        _bad(o_velocity_world=[0.1, 0.2]),
        _bad(o_velocity_world=[0.1, 0.2, None]),
        _bad(obstacles=[_GOOD["obstacles"][0]] * 65),  # too many
        b'{"v": 1, "type": "scene", "seq": 0, "episode": 0, "stamp_s": 0, "q": ["a"], "balls": []}',
        b"[" * 100000,
        _bad().replace(b'"seq": 0', b'"seq": ' + b"9" * 5000),  # past Python's 4300-digit
        # limit for int(str): json.loads raises a plain ValueError
        _bad(stamp_s=10**400),  # an integer no float holds: math.isfinite overflows
        b'{"v": 1, "type": "scene", "seq": 0, "episode": 0, "stamp_s": 0, "q": [0, 0, 0, 0, 0, 0],'
        b' "balls": []}',  # 6 joint angles, not 7
    ],
)
def test_decode_rejects_malformed(payload):
    with pytest.raises(ProtocolError):
        decode(payload)


def test_huge_length_prefix_is_an_error():
    with pytest.raises(ProtocolError, match="exceeds"):
        FrameReader().feed(struct.pack(">I", MAX_PAYLOAD_BYTES + 1) + b"x")


def test_non_loopback_host_refused():
    with pytest.raises(ValueError, match="loopback"):
        check_loopback("0.0.0.0")
    with pytest.raises(ValueError, match="loopback"):
        EstimateClient("10.0.0.1", 5555)


class FakeClock:
    """A clock that stands still until the test moves it (seconds)."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


@contextlib.contextmanager
def _connected(clock=time.monotonic):
    """A server and a client connected to it (both counted), the client's stall measured
    on ``clock``; every wait is on a condition, bounded only to fail a broken link."""
    server = EstimateServer(port=0)
    client = EstimateClient(port=server.port, reconnect_s=0.02, stall_s=0.3, clock=clock)
    try:
        assert client.wait_connected(10.0)
        assert _wait(lambda: server.n_clients > 0)
        yield server, client
    finally:
        client.close()
        server.close()


@pytest.fixture
def link():
    with _connected() as pair:
        yield pair


def test_estimates_and_scenes_flow_both_ways(link):
    server, client = link
    assert client.send_scene(SceneMsg(1, 0.5, (0.0,) * 7))
    scene = server.next_scene(2.0)
    assert scene is not None and scene.seq == 1
    server.publish(_est(1, 0.5, n=2))
    got = client.wait_for(0.5, 2.0)
    assert got == _est(1, 0.5, n=2)
    assert client.wait_for(0.6, 0.05) is None  # nothing newer: a dropped frame


def test_late_message_is_dropped(link):
    server, client = link
    server.publish(_est(2, 1.0))
    assert client.wait_for(1.0, 2.0) is not None
    server.publish(_est(3, 0.5))  # older frame arriving after a newer one
    server.publish(_est(4, 1.2))
    assert client.wait_for(1.2, 2.0).seq == 4
    assert client.stats.late == 1
    client.start_episode(1)
    assert client.latest() is None
    server.publish(_est(5, 9.0))  # an in-flight estimate of episode 0: ignored
    server.publish(EstimateMsg(6, 0.1, 0.0, (), episode=1))
    got = client.wait_for(0.0, 2.0)
    assert got is not None and got.episode == 1 and got.seq == 6


@pytest.mark.parametrize(
    "garbage",
    [
        b"\x00\x00\x00\x05hello",  # framed, not JSON
        struct.pack(">I", 2**31) + b"junk",  # huge length
        b"\x00\x00\x00\x40" + b"abc",  # truncated frame that stalls
        json.dumps({"v": 1, "type": "estimate", "seq": "x"}).encode(),  # unframed JSON
        struct.pack(">I", len(_bad(stamp_s=10**400))) + _bad(stamp_s=10**400),  # framed, huge int
    ],
)
def test_garbage_on_socket_then_recovery(link, garbage):
    server, client = link
    server.send_raw(garbage)
    # whatever the client made of it, it never raises, and a good estimate gets through,
    # on the same connection or after a reconnect: estimates are published until one is
    # taken (each after the garbage on the stream, so the garbage was read before it)
    k = 0

    def one_through() -> bool:
        nonlocal k
        if server.n_clients > 0:
            server.publish(_est(10 + k, 2.0 + k))
            k += 1
        return client.wait_for(2.0, 0.05) is not None

    assert _wait(one_through, timeout=30.0)
    assert client.latest() is not None and client.latest().frame_stamp_s >= 2.0
    assert client.stats.malformed >= 1 or client.stats.disconnects >= 1


def test_dead_peer_then_reconnect():
    server = EstimateServer(port=0)
    port = server.port
    client = EstimateClient(port=port, reconnect_s=0.02)
    try:
        assert client.wait_connected(2.0)
        server.close()
        assert _wait(lambda: not client.connected)
        assert client.send_scene(SceneMsg(0, 0.0, ())) is False
        assert client.wait_for(0.0, 0.05) is None
        server = EstimateServer(port=port)
        assert client.wait_connected(3.0)
        assert _wait(lambda: server.n_clients > 0)
        server.publish(_est(0, 3.0))
        assert client.wait_for(3.0, 2.0) is not None
        assert client.stats.connects == 2
    finally:
        client.close()
        server.close()


def test_client_tolerates_a_raw_socket_server_sending_noise():
    rng_bytes = bytes(range(256)) * 8
    with socket.create_server(("127.0.0.1", 0)) as srv:
        port = srv.getsockname()[1]
        client = EstimateClient(port=port, reconnect_s=0.02, stall_s=0.2)
        try:
            conn, _ = srv.accept()
            conn.sendall(rng_bytes)
            conn.close()
            assert _wait(lambda: client.stats.disconnects >= 1)
            assert client.latest() is None
        finally:
            client.close()


def test_a_peer_sending_a_huge_integer_does_not_silence_the_server():
    server = EstimateServer(port=0)
    try:
        with socket.create_connection(("127.0.0.1", server.port)) as sock:
            assert _wait(lambda: server.n_clients == 1)
            bad = _bad(stamp_s=10**400)
            sock.sendall(struct.pack(">I", len(bad)) + bad)
            sock.sendall(encode(SceneMsg(7, 0.5, (0.0,) * 7)))
            scene = server.next_scene(2.0)
            assert scene is not None and scene.seq == 7  # the reader lived on
            assert server.stats.malformed == 1
    finally:
        server.close()


def test_a_flowing_stream_whose_reads_end_mid_message_is_not_dropped():
    """Every send ends part-way into the next message, for longer than stall_s (0.3 s of
    the client's clock, moved 1/30 s before each send, each read before the next is sent):
    data keeps coming, so the client must not take it for a stall."""
    clock = FakeClock()
    with _connected(clock) as (server, client):
        frames = [encode(_est(k, 1.0 + k / 30)) for k in range(25)]
        server.send_raw(frames[0][:5])
        for k in range(24):  # each chunk is read (its message counted) before the next
            clock.now += 1 / 30
            server.send_raw(frames[k][5:] + frames[k + 1][:5])  # 0.8 s in all
            assert _wait(lambda k=k: client.stats.received == k + 1 or client.stats.malformed)
        assert client.wait_for(1.0 + 23 / 30, 10.0) is not None
        assert client.stats.disconnects == 0 and client.stats.malformed == 0


def test_a_partial_frame_stalls_after_stall_s_of_the_client_s_clock():
    """A frame cut short and nothing after it: the client drops the connection once
    stall_s (0.3 s) of its clock has passed since the partial frame came, and not before,
    however long the machine takes to run its reader."""
    clock = FakeClock()
    with _connected(clock) as (server, client):
        sent_at = clock.now
        server.send_raw(encode(_est(0, 1.0))[:9])
        dropped_at = None
        while dropped_at is None and clock.now - sent_at < 1.0:
            clock.now += 0.1  # then give the reader (it looks every 0.05 s) time to see it
            if _wait(lambda: client.stats.malformed > 0, timeout=0.5):
                dropped_at = clock.now  # at or after the clock's time when it dropped
        if dropped_at is None and _wait(lambda: client.stats.malformed > 0):  # a slow reader
            dropped_at = clock.now
        assert dropped_at is not None, "a stalled frame was never dropped"
        assert dropped_at - sent_at > client.stall_s
        assert _wait(lambda: client.stats.disconnects >= 1)


def test_the_estimate_of_a_frame_is_found_after_the_next_frame_s_came(link):
    """A server faster than the latency answers frame k + 1 before the controller asks for
    frame k: only the newest was kept, so every frame had counted as a dropout."""
    server, client = link
    for k in range(3):
        assert client.send_scene(SceneMsg(k, k / 30, (0.0,) * 7))
    for k in range(3):
        server.publish(_est(k, k / 30))
    assert _wait(lambda: client.stats.received == 3)
    assert [client.wait_for(k / 30, 0.5).frame_stamp_s for k in range(3)] == [0, 1 / 30, 2 / 30]


def test_an_estimate_from_the_future_is_malformed_not_the_newest(link):
    """One estimate of a frame never sent (frame_stamp 1e6) had held the newest place, and
    every real estimate after it was taken for late; a track seen after its frame had an
    age below zero, fresh for ever."""
    server, client = link
    assert client.send_scene(SceneMsg(0, 0.5, (0.0,) * 7))
    server.publish(_est(0, 1e6))
    server.publish(_est(1, 0.5))
    got = client.wait_for(0.5, 2.0)
    assert got is not None and got.seq == 1 and client.latest().seq == 1
    assert client.stats.malformed == 1 and "never sent" in client.last_error
    future = EstimateMsg(2, 0.6, 0.5, (ObstacleMsg((0, 0, 0), 0.05, 0.0, "b", 0.9, 0, 0.9),))
    with pytest.raises(ProtocolError, match="last_seen_s is after frame_stamp_s"):
        decode(encode(future)[4:])


def test_a_second_controller_is_greeted_busy_and_the_first_kept(link):
    """Two controllers on one vlink perceive had shared its scene slot: each took the
    other's ball for its own obstacle in half the frames."""
    server, first = link
    assert first.wait_greeted(2.0) is not None and not first.hello.busy
    second = EstimateClient(port=server.port, reconnect_s=0.02)
    try:
        hello = second.wait_greeted(2.0)
        assert hello is not None and hello.busy and server.stats.refused >= 1
        assert server.n_clients == 1
        server.publish(_est(0, 0.1))
        assert first.wait_for(0.1, 2.0) is not None and second.latest() is None
    finally:
        second.close()


def test_the_preflight_tells_a_silent_listener_and_a_busy_server_from_vlink_perceive():
    """A listener that accepts and never answers had passed the preflight in 0.01 s, and the
    study then ran blind (0 frames, a collision, exit 0)."""
    from vlink.errors import ConfigError
    from vlink.runtime.config import TransportConfig
    from vlink.runtime.perception import RuntimePerceptionConfig, shared_client, wait_for_server

    with socket.create_server(("127.0.0.1", 0)) as silent:
        port = silent.getsockname()[1]
        rc = RuntimePerceptionConfig(
            mode="tcp", transport=TransportConfig(port=port, connect_wait_s=0.5)
        )
        try:
            with pytest.raises(ConfigError, match=r"is not a vlink perceive of this version"):
                wait_for_server(rc)
        finally:
            shared_client(rc.transport).close()
    with EstimateServer(port=0) as server:
        taken = EstimateClient(port=server.port)
        try:
            assert taken.wait_greeted(2.0) is not None
            rc = RuntimePerceptionConfig(
                mode="tcp", transport=TransportConfig(port=server.port, connect_wait_s=2.0)
            )
            with pytest.raises(ConfigError, match=r"serves another controller"):
                wait_for_server(rc)
            shared_client(rc.transport).close()
        finally:
            taken.close()


class _AnsweredWhileSending:
    """The client's socket, whose ``sendall`` returns only once the server has answered the
    scene and the client's reader has taken the answer in: a server faster than the
    sender's own bookkeeping, made certain instead of left to the scheduler."""

    def __init__(self, sock, server, client):
        self._sock, self._server, self._client = sock, server, client

    def sendall(self, data):
        self._sock.sendall(data)
        scene = self._server.next_scene(2.0)
        assert scene is not None
        before = self._client.stats.received + self._client.stats.malformed
        self._server.publish(_est(scene.seq, scene.stamp_s))
        assert _wait(lambda: self._client.stats.received + self._client.stats.malformed > before)

    def __getattr__(self, name):
        return getattr(self._sock, name)


def test_an_estimate_back_before_send_scene_returns_is_that_frame_s(link):
    """The reader had judged the estimate of a scene not yet recorded as sent, called it an
    estimate of a frame never sent (malformed) and dropped it: with a fast server (one that
    answers from a cache, or on another core) the frame was lost."""
    server, client = link
    client.start_episode(0)
    assert client.send_scene(SceneMsg(0, 0.5, (0.0,) * 7))  # the episode's first scene
    assert server.next_scene(2.0) is not None
    server.publish(_est(0, 0.5))
    assert client.wait_for(0.5, 2.0) is not None
    client._sock = _AnsweredWhileSending(client._sock, server, client)
    assert client.send_scene(SceneMsg(1, 0.6, (0.0,) * 7))
    got = client.wait_for(0.6, 2.0)
    assert got is not None and got.frame_stamp_s == 0.6
    assert client.stats.malformed == 0, client.last_error


def test_a_wait_for_an_estimate_ends_when_the_connection_drops(link):
    """The peer dies while the controller waits for its frame: the wait ends then (the
    scene went with the connection), not at the timeout, which had frozen the control loop
    for frame_timeout_s after a perception process died."""
    import threading

    class Waiting(threading.Condition):
        """The client's condition, telling when someone waits on it."""

        entered = threading.Event()

        def wait(self, timeout=None):
            self.entered.set()
            return super().wait(timeout)

    server, client = link
    client._cv = cv = Waiting()
    assert client.send_scene(SceneMsg(0, 0.5, (0.0,) * 7))
    assert server.next_scene(10.0) is not None  # taken, never answered
    got: list = []
    waiter = threading.Thread(target=lambda: got.append(client.wait_for(0.5, 20.0)))
    waiter.start()
    assert cv.entered.wait(10.0)  # the waiter is in its wait
    server.close()
    waiter.join(timeout=10.0)
    assert not waiter.is_alive(), "wait_for waited on after the connection dropped"
    assert got == [None] and client.stats.disconnects >= 1
