"""Live out over loopback: real receivers (a python-osc server, a Live Link Face reader of our own
and PyLiveLinkFace) get every frame of a streamed GRID utterance, with the streaming session's
weights; `lipsync live` streams a file on the wall clock without a sound device; a bad host is
one line and exit 2, and so is a block size out of range; an absent receiver is tolerated; a
full queue drops its oldest frame, and the queue is bounded in time, so a sender thread
held up for longer than 32 frames drops nothing."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import soundfile as sf
from desktop_env import pulseaudio_null_sink
from pythonosc.dispatcher import Dispatcher
from pythonosc.osc_message import OscMessage
from pythonosc.osc_server import BlockingOSCUDPServer
from readers import livelink_face
from shared_data import require_shared

from lipsync_studio.cli import main
from lipsync_studio.config import ConvertConfig
from lipsync_studio.io.export.name_map import arkit_name
from lipsync_studio.io.live_out import (
    QUEUE_FRAMES,
    QUEUE_SECONDS,
    LiveSender,
    StreamTarget,
    VmcEncoder,
    open_sender,
)
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.pipeline.live import FileStream, LiveStatus, MicrophoneStream

UTTERANCE = "bbaf2n"
RATE = 16000


@pytest.fixture(scope="module")
def speech() -> Path:
    return require_shared("grid_s1", "utts", f"{UTTERANCE}.wav")


@pytest.fixture(scope="module")
def short_speech(speech: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The first 1.5 s of the utterance (silence, then speech) at 16 kHz."""
    from lipsync_studio.io.audio import load_audio

    path = tmp_path_factory.mktemp("speech") / "short.wav"
    sf.write(str(path), load_audio(speech, RATE).samples[: int(1.5 * RATE)], RATE, subtype="PCM_16")
    return path


def session_weights(default_pipeline: Pipeline, path: Path) -> np.ndarray:
    """The streaming session's weights [shape=(T, J)] for a file, pushed in the microphone's
    blocks (the paper solver's iteration budget lets rounding-level changes in its input, such
    as another block split of the FFTs, move a weight by more than 1e-6)."""
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.io.audio_device import BLOCK_FRAMES

    samples = load_audio(path, RATE).samples
    session = default_pipeline.stream(ConvertConfig())
    return np.vstack(
        [session.push(samples[at : at + BLOCK_FRAMES])[1] for at in range(0, len(samples), BLOCK_FRAMES)]
    )


def arkit_expected(names: tuple[str, ...], weights: np.ndarray) -> dict[str, np.ndarray]:
    """ARKit name -> (T,) mean of the head channels with that ARKit name."""
    groups: dict[str, list[int]] = {}
    for j, name in enumerate(names):
        a = arkit_name(name)
        if a is not None:
            groups.setdefault(a, []).append(j)
    return {a: weights[:, cols].mean(axis=1) for a, cols in groups.items()}


def enlarge_receive_buffer(sock: socket.socket) -> None:
    """4 MB for the kernel to hold datagrams while a receiver in Python is starved of the CPU
    (the default ~200 kB holds about 50 VMC frames)."""
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    try:
        sock.setsockopt(socket.SOL_SOCKET, force or socket.SO_RCVBUF, 4 << 20)
    except OSError:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)


class OscReceiver:
    """A python-osc server on a loopback port, handling datagrams one at a time, in order."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, tuple[Any, ...]]] = []
        self.arrivals: list[float] = []
        dispatcher = Dispatcher()
        dispatcher.set_default_handler(self._handle)
        self.server = BlockingOSCUDPServer(("127.0.0.1", 0), dispatcher)
        enlarge_receive_buffer(self.server.socket)
        self.port = self.server.server_address[1]
        self.thread = threading.Thread(target=self.server.serve_forever, args=(0.05,), daemon=True)
        self.thread.start()

    def _handle(self, address: str, *args: Any) -> None:
        self.messages.append((address, args))
        self.arrivals.append(time.monotonic())

    def frames(self) -> list[list[tuple[str, float]]]:
        """The (name, value) lists between Apply messages; a trailing partial frame fails."""
        frames: list[list[tuple[str, float]]] = []
        current: list[tuple[str, float]] = []
        for address, args in self.messages:
            if address == "/VMC/Ext/Blend/Val":
                assert len(args) == 2 and isinstance(args[0], str) and isinstance(args[1], float)
                current.append((args[0], args[1]))
            else:
                assert address == "/VMC/Ext/Blend/Apply" and args == ()
                frames.append(current)
                current = []
        assert current == [], "values after the last Apply"
        return frames

    def wait_for(self, count: int, seconds: float = 5.0) -> None:
        """Until ``count`` frames have arrived, or nothing more arrives for 0.3 s."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            seen = len(self.messages)
            if sum(a.endswith("Apply") for a, _ in self.messages) >= count:
                return
            time.sleep(0.3)
            if len(self.messages) == seen:
                return

    def apply_times(self) -> list[float]:
        return [t for (a, _), t in zip(self.messages, self.arrivals, strict=True) if a.endswith("Apply")]

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


@pytest.fixture
def osc() -> Iterator[OscReceiver]:
    receiver = OscReceiver()
    yield receiver
    receiver.close()


def udp_receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    enlarge_receive_buffer(sock)
    sock.settimeout(0.5)
    return sock


def drain(sock: socket.socket) -> list[bytes]:
    packets = []
    while True:
        try:
            packets.append(sock.recv(4096))
        except TimeoutError:
            return packets


@pytest.mark.parametrize("bundled", [True, False], ids=["bundled", "unbundled"])
def test_vmc_receiver_gets_every_frame_in_order(default_pipeline, short_speech, osc, bundled) -> None:
    expected_weights = session_weights(default_pipeline, short_speech)
    expected = arkit_expected(default_pipeline.names, expected_weights)
    # A queue as long as the clip: what arrives is checked here, dropping in its own test.
    target = StreamTarget("vmc", port=osc.port, bundled=bundled)
    sender = open_sender(target, channel_names=default_pipeline.names, queue_frames=1000)
    stream = FileStream(default_pipeline, [sender], short_speech, config=ConvertConfig(), output_device=False)
    status = stream.run()
    sender.close()
    osc.wait_for(len(expected_weights))
    frames = osc.frames()
    assert status.clock == "wall" and status.frames_made == len(expected_weights)
    assert sender.frames_dropped == 0 and sender.frames_sent == len(expected_weights)
    assert len(frames) == len(expected_weights)
    assert sender.packets_sent == len(frames) * (1 if bundled else len(expected) + 1)
    for t, frame in enumerate(frames):
        assert [n for n, _ in frame] == [n for n, _ in frames[0]]
        for name, value in frame:
            assert value == pytest.approx(expected[name][t], abs=1e-6), (t, name)
    assert sorted(n for n, _ in frames[0]) == sorted(expected)
    jaw = np.array([dict(f)["jawOpen"] for f in frames])
    assert jaw.max() > 0.1 and jaw.std() > 0.02, "the stream must carry the mouth's movement"


def test_vmc_names_casing_and_vrm_presets() -> None:
    names = (
        "jawOpen",
        "mouthPucker",
        "mouthFunnel",
        "browInnerUp_L",
        "browInnerUp_R",
        "eyeBlink_L",
        "eyeBlink_R",
    )
    w = np.array([0.8, 0.0, 0.0, 0.2, 0.6, 0.0, 0.0])
    pascal = VmcEncoder(names, casing="pascal", vrm_presets=False, bundled=False)
    assert pascal.names == (
        "EyeBlinkLeft",
        "EyeBlinkRight",
        "JawOpen",
        "MouthFunnel",
        "MouthPucker",
        "BrowInnerUp",
    )
    assert dict(zip(pascal.names, pascal.values(w), strict=True))["BrowInnerUp"] == pytest.approx(0.4)
    packets = pascal.packets(w)
    assert len(packets) == len(pascal.names) + 1 and isinstance(packets[-1], OscMessage)
    assert packets[-1].address == "/VMC/Ext/Blend/Apply"
    lower = VmcEncoder(names, casing="lower", vrm_presets=False, bundled=True)
    assert "jawopen" in lower.names and len(lower.packets(w)) == 1
    vrm = VmcEncoder(names, casing="arkit", vrm_presets=True, bundled=True)
    assert vrm.names == ("A", "I", "U", "E", "O", "Blink")

    def presets(**arkit: float) -> dict[str, float]:
        frame = np.array([arkit.get(n.replace("_L", "").replace("_R", ""), 0.0) for n in names])
        return dict(zip(vrm.names, vrm.values(frame).tolist(), strict=True))

    open_jaw = presets(jawOpen=1.0)
    assert open_jaw["A"] == 1.0 and max(v for k, v in open_jaw.items() if k != "A" and k != "O") == 0.0
    assert presets(mouthPucker=1.0)["U"] == 1.0 and presets(mouthPucker=1.0)["A"] == 0.0
    assert presets(mouthFunnel=1.0)["O"] == 1.0
    assert presets(eyeBlink=1.0)["Blink"] == 1.0 and presets()["Blink"] == 0.0


@pytest.mark.parametrize("bundled", [True, False], ids=["bundled", "unbundled"])
@pytest.mark.parametrize("vrm", [False, True], ids=["arkit", "vrm"])
def test_vmc_datagrams_are_python_osc_builds_byte_for_byte(default_pipeline, rng, bundled, vrm) -> None:
    encoder = VmcEncoder(default_pipeline.names, casing="pascal", vrm_presets=vrm, bundled=bundled)
    for weights in (
        rng.random(len(default_pipeline.names)),
        np.zeros(len(default_pipeline.names)),
        np.ones(len(default_pipeline.names)),
    ):
        assert encoder.datagrams(weights) == [p.dgram for p in encoder.packets(weights)]


def test_livelink_packets_decode_with_subject_order_and_frame_times(default_pipeline, short_speech) -> None:
    from lipsync_studio.core.timing import mfcc_frame_times

    weights = session_weights(default_pipeline, short_speech)
    expected = arkit_expected(default_pipeline.names, weights)
    times = mfcc_frame_times(len(weights), default_pipeline.model.feature_config)
    receiver = udp_receiver()
    target = StreamTarget("livelink", port=receiver.getsockname()[1], subject="TestSubject", fps=60.0)
    sender = open_sender(target, channel_names=default_pipeline.names, queue_frames=1000)
    FileStream(default_pipeline, [sender], short_speech, config=ConvertConfig(), output_device=False).run()
    sender.close()
    raw = drain(receiver)
    receiver.close()
    packets = [livelink_face.decode(p) for p in raw]
    assert len(packets) == len(weights) == sender.frames_sent
    assert {p.subject for p in packets} == {"TestSubject"} and {p.version for p in packets} == {6}
    assert len({p.device_id for p in packets}) == 1 and len(packets[0].device_id) == 36
    assert {p.rate for p in packets} == {(60, 1)}
    got_times = np.array([p.seconds for p in packets])
    np.testing.assert_allclose(got_times, times, atol=1e-5)
    assert all(0.0 <= p.sub_frame < 1.0 for p in packets)
    np.testing.assert_array_equal([p.frame_number for p in packets], np.floor(times * 60 + 1e-9))
    for name in livelink_face.APPLE_ORDER:
        got = np.array([p.blendshapes[name] for p in packets])
        np.testing.assert_allclose(got, expected.get(name, np.zeros(len(packets))), atol=1e-6, err_msg=name)
    assert all(v == 0.0 for p in packets for v in p.pose.values())
    # Apple's order puts jawLeft (index 15) before jawRight (16): a known answer for one frame.
    one = StreamTarget("livelink", port=9, subject="s")
    probe = open_sender(one, channel_names=("jawRight", "jawLeft"))
    probe.close()
    from lipsync_studio.io.live_out import LiveLinkFaceEncoder

    packet = livelink_face.decode(
        LiveLinkFaceEncoder(("jawRight", "jawLeft"), subject="s", fps=30).packet(
            np.array([0.25, 0.75]), frame_time=1.5
        )
    )
    assert packet.blendshapes["jawLeft"] == 0.75 and packet.blendshapes["jawRight"] == 0.25
    assert packet.frame_number == 45 and packet.sub_frame == 0.0 and packet.rate == (30, 1)


def test_trajectory_file_streams_its_first_seconds(default_pipeline, short_speech) -> None:
    """The non-causal method streams the whole-clip conversion, frame i at i / 100 s, and
    ``seconds`` stops the stream there."""
    from lipsync_studio.io.audio import load_audio

    config = ConvertConfig(method="trajectory")
    batch = default_pipeline.convert_audio(load_audio(short_speech, RATE), ConvertConfig(method="trajectory"))
    expected = arkit_expected(default_pipeline.names, batch.weights)
    receiver = udp_receiver()
    sender = open_sender(
        StreamTarget("livelink", port=receiver.getsockname()[1], fps=100.0),
        channel_names=default_pipeline.names,
    )
    status = FileStream(default_pipeline, [sender], short_speech, config=config, output_device=False).run(
        seconds=0.5
    )
    sender.close()
    packets = [livelink_face.decode(p) for p in drain(receiver)]
    receiver.close()
    assert status.frames_made == len(packets) == 51 and status.seconds == pytest.approx(0.5)
    np.testing.assert_array_equal([p.frame_number for p in packets], np.arange(51))
    for name in ("jawOpen", "mouthFunnel", "mouthSmileLeft"):
        np.testing.assert_allclose([p.blendshapes[name] for p in packets], expected[name][:51], atol=1e-6)


def test_a_stream_reports_its_status_as_it_goes_and_ends_on_the_last(default_pipeline, short_speech) -> None:
    """On the wall clock a 1.5 s file streams for at least 1.5 s, so a status every 0.2 s is due
    seven times (the loop reports at most once a pass, so a busy machine may report a few
    fewer); each counts the frames made so far, none more than ``run`` returns at the end."""
    seen: list[LiveStatus] = []
    sender = open_sender(StreamTarget("vmc", port=9), channel_names=default_pipeline.names)
    stream = FileStream(default_pipeline, [sender], short_speech, config=ConvertConfig(), output_device=False)
    final = stream.run(on_status=seen.append, status_interval=0.2)
    sender.close()
    assert len(seen) >= 3
    made = [s.frames_made for s in seen]
    assert made == sorted(made) and 0 < made[-1] <= final.frames_made
    assert all(s.source == "short.wav" and s.clock == "wall" for s in [*seen, final])


def test_pylivelinkface_reads_our_packets(default_pipeline) -> None:
    import pylivelinkface  # the [test] extra installs it

    from lipsync_studio.io.live_out import LiveLinkFaceEncoder

    encoder = LiveLinkFaceEncoder(default_pipeline.names, subject="Avatar", fps=60)
    weights = np.linspace(0.0, 1.0, len(default_pipeline.names))
    found, face = pylivelinkface.PyLiveLinkFace.decode(encoder.packet(weights, frame_time=2.25))
    assert found and face.name == "Avatar" and face.uuid.endswith(encoder.device_id)
    assert face._frames == 135 and face.fps == 60
    ours = livelink_face.decode(encoder.packet(weights, frame_time=2.25))
    for k, shape in enumerate(pylivelinkface.FaceBlendShape):
        if k < 52:
            assert shape.name[0].lower() + shape.name[1:] == livelink_face.APPLE_ORDER[k]
            assert face.get_blendshape(shape) == pytest.approx(ours.blendshapes[livelink_face.APPLE_ORDER[k]])


def test_lipsync_live_file_without_sound_device_streams_on_the_wall_clock(
    short_speech, osc, tmp_path
) -> None:
    env = dict(os.environ, PULSE_SERVER="unix:" + str(tmp_path / "no-such-socket"))
    result = subprocess.run(
        [sys.executable, "-m", "lipsync_studio.cli", "live", "--file", str(short_speech),
         "--vmc", f"127.0.0.1:{osc.port}", "--casing", "pascal"],
        env=env, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    lines = result.stdout.strip().splitlines()
    assert lines[-1].startswith("done (wall clock)"), result.stdout
    assert any(
        "packets" in line and "level" in line and "latency" in line and "xruns" in line for line in lines[:-1]
    )
    osc.wait_for(148)
    frames, arrivals = osc.frames(), osc.apply_times()
    assert len(frames) >= 140 and "JawOpen" in dict(frames[0])
    # Paced by the clock: 1.5 s of frames take about 1.5 s to arrive, not a burst.
    span = arrivals[-1] - arrivals[0]
    assert 1.2 < span < 2.5, span


def test_bad_host_or_port_is_one_line_and_exit_2(short_speech, capsys) -> None:
    for flag, address in (("--vmc", "no-such-host.invalid:39539"), ("--livelink", "127.0.0.1:99999")):
        code = main(["live", "--file", str(short_speech), flag, address])
        err = capsys.readouterr().err
        assert code == 2, err
        assert err.count("\n") == 1 and err.startswith("lipsync live: error:"), err
    assert "does not resolve" in main_err(["live", "--vmc", "no-such-host.invalid"], capsys)


def test_block_ms_reaches_the_microphone_and_is_checked(capsys, monkeypatch) -> None:
    from lipsync_studio.io.audio_device import BLOCK_FRAMES
    from lipsync_studio.pipeline.live import block_frames, default_block_ms

    assert block_frames(10) == 160 and block_frames(default_block_ms()) == BLOCK_FRAMES == 320
    blocks: list[int] = []

    def run(self: MicrophoneStream, **_: Any) -> Any:
        blocks.append(self.blocksize)
        return self.status()

    monkeypatch.setattr(MicrophoneStream, "run", run)
    assert main(["live", "--block-ms", "10", "--vmc", "127.0.0.1:39539"]) == 0
    assert main(["live", "--vmc", "127.0.0.1:39539"]) == 0
    assert blocks == [160, BLOCK_FRAMES]
    capsys.readouterr()
    err = main_err(["live", "--block-ms", "2"], capsys)
    assert err.count("\n") == 1 and "5 to 100 ms, got 2 ms" in err, err


def main_err(argv: list[str], capsys) -> str:
    assert main(argv) == 2
    return capsys.readouterr().err


def test_absent_receiver_is_tolerated(default_pipeline) -> None:
    probe = udp_receiver()
    port = probe.getsockname()[1]
    probe.close()
    for protocol in ("vmc", "livelink"):
        sender = open_sender(StreamTarget(protocol, port=port), channel_names=default_pipeline.names)
        for t in range(30):
            sender.send(np.full(len(default_pipeline.names), 0.5), frame_time=t / 100)
            time.sleep(0.002)
        sender.close()
        assert sender.frames_sent + sender.frames_dropped == 30 and sender.frames_sent > 0
        assert sender.target_text == f"{'VMC' if protocol == 'vmc' else 'Live Link Face'} 127.0.0.1:{port}"


def _held_sender(
    *, queue_frames: int = QUEUE_FRAMES, queue_seconds: float = QUEUE_SECONDS
) -> tuple[LiveSender, list[float], threading.Event, threading.Event]:
    """A sender whose packets are each frame's time, and whose thread holds in its first send
    until ``release`` is set (``entered`` says it got there): the network stalled at will."""
    entered, release = threading.Event(), threading.Event()
    sent: list[float] = []

    def transmit(packet: float) -> None:
        entered.set()
        release.wait(5)
        sent.append(packet)

    sender = LiveSender(
        encode=lambda w, t: [t], transmit=transmit, close_transport=lambda: None,
        n_channels=2, target_text="test", queue_frames=queue_frames, queue_seconds=queue_seconds,
    )  # fmt: skip
    return sender, sent, entered, release


def test_full_queue_drops_the_oldest_frame() -> None:
    sender, sent, entered, release = _held_sender(queue_frames=3)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    started = time.perf_counter()
    for t in range(1, 11):
        sender.send(np.zeros(2), frame_time=float(t))
    assert time.perf_counter() - started < 0.5, "send must not wait for the network"
    assert sender.frames_dropped == 7
    release.set()
    sender.close()
    assert sent == [0.0, 8.0, 9.0, 10.0] and sender.frames_sent == 4 and sender.packets_sent == 4
    assert sender.frames_queued == 11 == sender.frames_sent + sender.frames_dropped
    with pytest.raises(Exception, match="closed"):
        sender.send(np.zeros(2), frame_time=11.0)
    with pytest.raises(Exception, match="2 weights"):
        LiveSender(
            encode=lambda w, t: [], transmit=lambda p: None, close_transport=lambda: None,
            n_channels=2, target_text="t",
        ).send(np.zeros(3), frame_time=0.0)  # fmt: skip


def test_queue_is_bounded_in_time_so_a_stalled_sender_thread_drops_nothing() -> None:
    """The sender thread held up while 60 frames come in a burst (0.6 s of frames, as when the
    converter catches up after the machine starved it), more than the old bound of 32 frames:
    none is dropped and all go out in order. A frame that has waited longer than
    ``queue_seconds`` is dropped when the next one comes."""
    assert QUEUE_SECONDS >= 1.0 and QUEUE_FRAMES >= 100 * QUEUE_SECONDS

    sender, sent, entered, release = _held_sender(queue_seconds=QUEUE_SECONDS)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    for k in range(1, 61):
        sender.send(np.zeros(2), frame_time=k / 100)
    release.set()
    sender.close()
    assert sender.frames_dropped == 0 and sent == [k / 100 for k in range(61)]
    assert sender.most_waiting == 60 and sender.longest_wait_seconds > 0

    sender, sent, entered, release = _held_sender(queue_seconds=0.2)
    sender.send(np.zeros(2), frame_time=0.0)
    assert entered.wait(5)
    for k in range(1, 4):
        sender.send(np.zeros(2), frame_time=float(k))
    time.sleep(0.3)
    sender.send(np.zeros(2), frame_time=4.0)
    release.set()
    sender.close()
    assert sender.frames_dropped == 3 and sent == [0.0, 4.0]
    with pytest.raises(Exception, match="positive"):
        LiveSender(
            encode=lambda w, t: [], transmit=lambda p: None, close_transport=lambda: None,
            n_channels=2, target_text="t", queue_seconds=0.0,
        )  # fmt: skip


@pytest.fixture(scope="module")
def pulse(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    from lipsync_studio.io.audio_device import rescan_devices

    with pulseaudio_null_sink(tmp_path_factory.mktemp("pulse")) as server:
        old = os.environ.get("PULSE_SERVER")
        os.environ["PULSE_SERVER"] = server
        rescan_devices()
        yield server
        if old is None:
            os.environ.pop("PULSE_SERVER", None)
        else:
            os.environ["PULSE_SERVER"] = old
        rescan_devices()


@pytest.mark.slow
def test_file_on_the_audio_clock_and_microphone_from_the_monitor(
    default_pipeline, speech, pulse, osc, tmp_path
) -> None:
    """Playback into the null sink streams over VMC on the sink's clock while the microphone
    records the sink's monitor through the live causal path and streams Live Link Face: both
    reach their receivers, and the microphone's frames, at their frame times, are the streaming
    session's conversion of what it recorded (kept as a 16-bit WAV, so to within its rounding)."""
    mic_receiver = udp_receiver()
    try:
        file_sender = open_sender(StreamTarget("vmc", port=osc.port), channel_names=default_pipeline.names)
        mic_target = StreamTarget("livelink", port=mic_receiver.getsockname()[1], fps=100.0)
        mic_sender = open_sender(mic_target, channel_names=default_pipeline.names)
        mic = MicrophoneStream(
            default_pipeline,
            [mic_sender],
            config=ConvertConfig(),
            device="pulse",
            wav_path=tmp_path / "mic.wav",
        )
        stop = threading.Event()
        statuses: list[Any] = []
        mic_thread = threading.Thread(target=lambda: statuses.append(mic.run(stop=stop)), daemon=True)
        mic_thread.start()
        try:
            time.sleep(0.3)
            played = FileStream(
                default_pipeline, [file_sender], speech, config=ConvertConfig(), output_device="pulse"
            )
            file_status = played.run()
            # Let the conversion catch up with the recording (it can fall behind on a loaded machine).
            deadline = time.monotonic() + 20
            while mic.frames_made < 100 * (0.3 + played.audio.seconds) and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            stop.set()
            mic_thread.join(10)
        assert not mic_thread.is_alive(), "the microphone stream did not stop"
        file_sender.close()
        mic_sender.close()
        assert file_status.clock == "audio"
        expected = session_weights(default_pipeline, speech)
        osc.wait_for(len(expected), 10)
        assert file_status.frames_made == len(expected)
        assert len(osc.frames()) == file_sender.frames_sent == len(expected) - file_sender.frames_dropped
        mic_status = statuses[0]
        packets = [livelink_face.decode(p) for p in drain(mic_receiver)]
        assert len(packets) == mic_sender.frames_sent == mic_status.frames_made - mic_sender.frames_dropped
        assert mic_status.frames_made > 300 and mic_status.latency_ms > 20
        # Frame k is centred at (k * hop + win / 2) / rate = (k + 1) / 100 s.
        index = np.round([p.seconds * 100 for p in packets]).astype(int) - 1
        assert np.all(np.diff(index) > 0), "frames in order, each at its own time"
        recorded = session_weights(default_pipeline, tmp_path / "mic.wav")
        truth = arkit_expected(default_pipeline.names, recorded)["jawOpen"]
        heard = np.array([p.blendshapes["jawOpen"] for p in packets])
        assert index[-1] < len(truth) and truth.max() > 0.1, "the monitor carried the speech"
        # The WAV's 16-bit rounding moves the paper solver's weights a little (measured mean
        # 2e-4); one frame off in time moves them thirty times as much.
        assert np.abs(heard - truth[index]).mean() < 2e-3
        assert np.corrcoef(heard, truth[index])[0, 1] > 0.995
    finally:
        mic_receiver.close()


@pytest.mark.slow
def test_lipsync_live_microphone_streams_until_ctrl_c(pulse, osc) -> None:
    import signal

    env = dict(os.environ, PULSE_SERVER=pulse)
    command = [sys.executable, "-m", "lipsync_studio.cli", "live", "--input", "pulse"]
    process = subprocess.Popen(
        [*command, "--vmc", f"127.0.0.1:{osc.port}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert process.stdout is not None
        deadline = time.monotonic() + 90
        lines: list[str] = []
        while time.monotonic() < deadline:
            line = process.stdout.readline()
            if not line:
                break
            lines.append(line)
            if " frames " in line and not line.split(" frames ")[1].startswith("0/"):
                break
        assert lines and process.poll() is None, (lines, process.stderr.read() if process.stderr else "")
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=30)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    assert "Traceback" not in err and out.strip().splitlines()[-1].startswith("done (microphone clock)")
    osc.wait_for(1)
    assert len(osc.frames()) > 0
