"""Live out over loopback: real receivers (a python-osc server, a Live Link Face reader of our own
and PyLiveLinkFace) get every frame of a streamed GRID utterance, with the streaming session's
weights; the non-causal method streams its first seconds; a stream reports its status as it
goes; an absent receiver is tolerated; and (slow) a file played into a PulseAudio null sink
streams on the sink's clock while the microphone streams what its monitor records."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from desktop_env import pulseaudio_null_sink
from live_out_helpers import RATE, UTTERANCE, drain, udp_receiver
from readers import livelink_face
from shared_data import require_shared

from lipsync_studio.config import ConvertConfig
from lipsync_studio.io.export.name_map import arkit_name
from lipsync_studio.io.live_out import StreamTarget, VmcEncoder, open_sender
from lipsync_studio.pipeline import Pipeline
from lipsync_studio.pipeline.live import FileStream, LiveStatus, MicrophoneStream


@pytest.fixture(scope="module")
def speech() -> Path:
    return require_shared("grid_s1", "utts", f"{UTTERANCE}.wav")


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
