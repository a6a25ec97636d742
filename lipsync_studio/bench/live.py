"""`lipsync bench --live` and `--soak MINUTES`: the live path's latency measured end to end, and
its health over a long run, on a private PulseAudio null sink.

The live bench plays a known signal (silence, then a speech onset, over and over) into the null
sink, records it from the sink's monitor with the app's recorder, converts it causally with the
pipeline's streaming session, streams VMC to a python-osc server on loopback, and times each
onset from the moment its first sample left the player (PortAudio's DAC time for it) to the first
packet in which jawOpen rises. The same onsets are timed to the app's paint of the head
(``mic_to_pixel_ms``) by ``bench.live_probe``, the app's window in a child process with a display
of its own. The delay is broken down per onset: sound the conversion needs after the onset
(window and response, rounded up to a block), capture (device and queues), compute, and send.

The reference is the time the null sink is due to play the onset. Its monitor hands the sound on
when the sink renders it, which is a few ms earlier, so ``capture`` can come out below zero; a
real microphone adds its own input latency, which no loopback can see.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lipsync_studio.bench.live_rig import (
    RISE,
    SPEECH_SECONDS,
    OnsetSignal,
    TimedPlayback,
    TimedSender,
    VmcReceiver,
    first_rise,
    lag_of,
    local_onset,
    onset_signal,
    start_microphone,
    warm_up,
)
from lipsync_studio.bench.rigs import null_sink, private_display
from lipsync_studio.errors import LipsyncError

logger = logging.getLogger(__name__)

TARGETS = {"mic_to_packet_median_ms": 60.0, "mic_to_packet_p95_ms": 90.0, "mic_to_pixel_median_ms": 90.0}
SOAK_RSS_TARGET_MB = 20.0
OTHER_BLOCKS = (160,)
"""Block sizes also timed, in the same run, beside the default (10 ms against 20 ms)."""


def _stats(ms: list[float]) -> dict[str, float | int]:
    a = np.asarray(ms)
    if a.size == 0:
        return {"n": 0}
    return {
        "n": int(a.size),
        "median": round(float(np.median(a)), 1),
        "p95": round(float(np.percentile(a, 95)), 1),
        "min": round(float(a.min()), 1),
        "max": round(float(a.max()), 1),
    }


def live_bench(pipeline: Any, *, blocksize: int | None = None, pixel: bool = True) -> dict[str, Any]:
    """``mic_to_packet_ms`` (median, p95) on the null sink with the default block size (or
    ``blocksize``), its breakdown per onset, the summed readout of ``io.latency`` beside it, the
    same with each block size of ``OTHER_BLOCKS`` in the same run, and (``pixel``)
    ``mic_to_pixel_ms`` from the app in a child process."""
    from lipsync_studio.io.audio_device import BLOCK_FRAMES, rescan_devices

    block = int(blocksize or BLOCK_FRAMES)
    signal = onset_signal()
    warm_up(pipeline)
    load = [round(os.getloadavg()[0], 2)]
    with null_sink():
        rescan_devices()
        out = _packet_run(pipeline, signal, block)
        by_block = {block: out["mic_to_packet_ms"]}
        for other in OTHER_BLOCKS:
            if other != block:
                by_block[other] = _packet_run(pipeline, signal, other)["mic_to_packet_ms"]
        out["mic_to_packet_ms_by_blocksize"] = {
            str(b): {k: v for k, v in by_block[b].items() if k in ("median", "p95")} for b in sorted(by_block)
        }
        if pixel:
            out.update(pixel_bench(pipeline, signal))
    load.append(round(os.getloadavg()[0], 2))
    out["live_bench"]["load_average"] = load
    packet = out["mic_to_packet_ms"]
    out["live_targets"] = {
        "mic_to_packet_median_ms": [packet.get("median"), TARGETS["mic_to_packet_median_ms"]],
        "mic_to_packet_p95_ms": [packet.get("p95"), TARGETS["mic_to_packet_p95_ms"]],
    }
    if "mic_to_pixel_ms" in out:
        out["live_targets"]["mic_to_pixel_median_ms"] = [
            out["mic_to_pixel_ms"].get("median"),
            TARGETS["mic_to_pixel_median_ms"],
        ]
    return out


def _packet_run(pipeline: Any, signal: OnsetSignal, block: int) -> dict[str, Any]:
    """One pass of ``signal`` through the null sink and the live path with ``block``-sample
    blocks: mic_to_packet_ms, its breakdown, the io.latency readout and the counts."""
    import soundfile as sf

    from lipsync_studio.io.latency import LiveLatency
    from lipsync_studio.io.live_out import StreamTarget, open_sender

    jaw = pipeline.names.index("jawOpen") if "jawOpen" in pipeline.names else 0
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        receiver = VmcReceiver()
        inner = open_sender(StreamTarget(protocol="vmc", port=receiver.port), channel_names=pipeline.names)
        sender = TimedSender(inner, jaw=jaw)
        wav = Path(tmp) / "live.wav"
        stream, stop, thread = start_microphone(pipeline, [sender], blocksize=block, wav=wav)
        time.sleep(0.5)
        player = TimedPlayback(signal.samples, signal.rate)
        player.start()
        player.done.wait(len(signal.samples) / signal.rate + 10)
        time.sleep(0.3)
        player.stop()
        fc = pipeline.model.feature_config
        readout = LiveLatency.of(
            stream.recorder,
            win_length=fc.win_length,
            feature_rate=fc.sample_rate,
            blocks=stream.blocks,
            compute_seconds=stream.compute_seconds,
        )
        stop.set()
        thread.join(10)
        inner.close()
        time.sleep(0.2)
        receiver.close()
        recorded, _ = sf.read(str(wav), dtype="float32")
    per_onset = _onset_breakdown(signal, player, recorded, sender, receiver, stream, block=block)
    status = stream.status()
    out["mic_to_packet_ms"] = _stats([o["total_ms"] for o in per_onset])
    out["mic_to_packet_breakdown_ms"] = {
        key: _stats([o[key] for o in per_onset]).get("median")
        for key in ("needed_sound_ms", "capture_ms", "compute_ms", "send_ms")
    }
    out["live_readout_ms"] = {
        "block": round(readout.block_ms, 1),
        "device": round(readout.device_ms, 1),
        "algorithmic": round(readout.algorithmic_ms, 1),
        "compute": round(readout.compute_ms, 2),
        "total": round(readout.total_ms, 1),
    }
    out["live_bench"] = {
        "blocksize": block,
        "onsets": len(signal.onsets),
        "onsets_timed": len(per_onset),
        "rise": RISE,
        "input_xruns": status.xruns,
        "output_underflows": player.underflows,
        "frames_made": status.frames_made,
        "frames_sent": inner.frames_sent,
        "frames_dropped": inner.frames_dropped,
        "frames_received": receiver.applies,
    }
    return out


def _onset_breakdown(
    signal: OnsetSignal,
    player: TimedPlayback,
    recorded: np.ndarray,
    sender: TimedSender,
    rx: VmcReceiver,
    stream: Any,
    *,
    block: int,
) -> list[dict[str, float]]:
    """Per onset: total (onset played -> first packet whose jawOpen rises) and its parts:
    the sound after the onset that the rising frame needs (its window's end, rounded up to the
    block that completes it), capture (device and queues: what is left before compute), the
    mean compute per block, and send (handed to the sender -> received on loopback)."""
    if len(recorded) == 0:
        raise LipsyncError("the live benchmark recorded nothing from the null sink's monitor")
    lag = lag_of(signal.samples, recorded)
    fc = stream.pipeline.model.feature_config
    times, values = np.asarray(rx.times), np.asarray(rx.values)
    sent, sent_values = np.asarray(sender.times), np.asarray(sender.values)
    frame_times = np.asarray(sender.frame_times)
    compute = stream.compute_seconds / max(stream.blocks, 1)
    rate, rows = signal.rate, []
    for onset in signal.onsets:
        t0 = player.sample_time(int(onset))
        until = t0 + SPEECH_SECONDS + 0.3
        t_packet = first_rise(times, values, t0, until=until)
        t_sent = first_rise(sent, sent_values, t0, until=until)
        if t_packet is None or t_sent is None:
            continue
        k = int(np.searchsorted(sent, t_sent))
        here = local_onset(signal, recorded, int(onset), lag)
        frame = round((frame_times[k] * fc.sample_rate - fc.win_length / 2) / fc.hop_length)
        complete = int(np.ceil((frame * fc.hop_length + fc.win_length) / block) * block)
        needed = (complete - here) / rate
        rows.append(
            {
                "total_ms": 1000 * (t_packet - t0),
                "needed_sound_ms": 1000 * needed,
                "capture_ms": 1000 * (t_sent - t0 - needed - compute),
                "compute_ms": 1000 * compute,
                "send_ms": 1000 * (t_packet - t_sent),
            }
        )
    return rows


PIXEL_STAGES = ("needed_sound", "capture", "compute", "to_gui", "wait_for_paint", "paint", "swap")
"""The stages of ``mic_to_pixel_ms``, in order; they add up to it (see ``pixel_bench``)."""


def pixel_bench(pipeline: Any, signal: OnsetSignal, *, block_ms: int | None = None) -> dict[str, Any]:
    """``mic_to_pixel_ms``: the app (``bench.live_probe``, in a child) records the null sink's monitor
    with the Block control at ``block_ms`` (its default when None) and paints the live head; each
    onset is timed to the buffer swap after the first paint whose jawOpen rises.

    The breakdown (``mic_to_pixel_breakdown_ms``, medians over the onsets, and
    ``mic_to_pixel_breakdown_mean_ms``, means, which add up to the mean total), per stage of
    ``PIXEL_STAGES``: the sound after the onset that the rising frame needs (its window's end,
    rounded up to the block that completes it); capture (device and queues: from then until the
    live worker began that block); its compute; the queue to the GUI thread; the wait for the
    paint to begin (the window's update request); the paint (``paintGL``); and the swap that
    presents it.
    """
    import soundfile as sf

    seconds = len(signal.samples) / signal.rate
    with tempfile.TemporaryDirectory() as tmp, private_display(dict(os.environ)) as env:
        wav = Path(tmp) / "probe.wav"
        command = [sys.executable, "-m", "lipsync_studio.bench.live_probe", "--seconds", str(seconds + 1.0)]
        command += ["--wav", str(wav)]
        if pipeline.model_path:
            command += ["--model", str(pipeline.model_path)]
        if block_ms is not None:
            command += ["--block-ms", str(block_ms)]
        child = subprocess.Popen(command, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert child.stdout is not None
        ready = child.stdout.readline().strip()
        if ready != "recording":
            child.kill()
            _, err = child.communicate(timeout=30)
            raise LipsyncError(
                "the app's live probe did not start: " + " | ".join(err.strip().splitlines()[-3:])
            )
        time.sleep(0.5)
        player = TimedPlayback(signal.samples, signal.rate)
        player.start()
        player.done.wait(seconds + 10)
        player.stop()
        stdout, err = child.communicate(timeout=120)
        if child.returncode != 0:
            raise LipsyncError("the app's live probe failed: " + " | ".join(err.strip().splitlines()[-3:]))
        recorded, _ = sf.read(str(wav), dtype="float32")
    probe = json.loads(stdout.strip().splitlines()[-1])
    rows = _pixel_breakdown(signal, player, recorded, probe)
    paints = np.asarray(probe["paint_times"])
    return {
        "mic_to_pixel_ms": _stats([r["total"] for r in rows]),
        "mic_to_pixel_breakdown_ms": {
            f"{key}_ms": _stats([r[key] for r in rows]).get("median") for key in PIXEL_STAGES
        },
        # Medians do not add up; means do, to the mean total.
        "mic_to_pixel_breakdown_mean_ms": {
            f"{key}_ms": round(float(np.mean([r[key] for r in rows])), 1) if rows else None
            for key in (*PIXEL_STAGES, "total")
        },
        "mic_to_pixel_probe": {
            "blocksize": probe["blocksize"],
            "paints": probe["paints"],
            "input_xruns": probe["input_xruns"],
            "paints_per_second": round(len(paints) / max(float(np.ptp(paints)), 1e-6), 1)
            if len(paints) > 1
            else 0,
        },
    }


def _pixel_breakdown(
    signal: OnsetSignal, player: TimedPlayback, recorded: np.ndarray, probe: dict[str, Any]
) -> list[dict[str, float]]:
    """Per onset, the ms from its play time to the swap that showed it rising, and the stages
    of ``PIXEL_STAGES`` (they add up to the total)."""
    if len(recorded) == 0:
        raise LipsyncError("the app's live probe recorded nothing from the null sink's monitor")
    lag = lag_of(signal.samples, recorded)
    hop, win, block = probe["hop_length"], probe["win_length"], probe["blocksize"]
    paints, jaw = np.asarray(probe["paint_times"]), np.asarray(probe["paint_jaw"])
    starts, presented = np.asarray(probe["paint_started"]), np.asarray(probe["presented_times"])
    made = np.asarray(probe["made"]).reshape(-1, 4)
    arrived = np.asarray(probe["arrived"]).reshape(-1, 2)
    rows = []
    for onset in signal.onsets:
        t0 = player.sample_time(int(onset))
        until = t0 + SPEECH_SECONDS + 0.3
        t_paint = first_rise(paints, jaw, t0, until=until)
        t_made = first_rise(made[:, 0], made[:, 1], t0, until=until)
        t_gui = first_rise(arrived[:, 0], arrived[:, 1], t0, until=until)
        if t_paint is None or t_made is None or t_gui is None:
            continue
        k = int(np.searchsorted(made[:, 0], t_made))
        frame = int(made[k, 2]) - 1  # the worker hands on the last frame of each block
        complete = int(np.ceil((frame * hop + win) / block) * block)
        needed = (complete - local_onset(signal, recorded, int(onset), lag)) / signal.rate
        compute = float(made[k, 3]) / 1000.0
        j = int(np.searchsorted(starts, t_paint)) - 1
        t_start = float(starts[j]) if j >= 0 else t_paint
        i = int(np.searchsorted(presented, t_paint))
        shown = float(presented[i]) if i < len(presented) else t_paint
        stages = {
            "needed_sound": needed,
            "capture": t_made - compute - t0 - needed,
            "compute": compute,
            "to_gui": t_gui - t_made,
            "wait_for_paint": t_start - t_gui,
            "paint": t_paint - t_start,
            "swap": shown - t_paint,
        }
        row = {key: 1000.0 * value for key, value in stages.items()}
        row["total"] = 1000.0 * (shown - t0)
        rows.append(row)
    return rows


# -- the soak ----------------------------------------------------------------------------------
def _rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def soak_bench(pipeline: Any, *, minutes: float) -> dict[str, Any]:
    """``minutes`` of the demo on a loop into the null sink, recorded, converted and streamed to a
    loopback receiver by ``pipeline.live.MicrophoneStream``: xruns, frames made against frames
    sent and received, where any were lost (blocks the recorder dropped, frames the sender's
    queue dropped, frames sent that the receiver never got), the load average each minute, and
    RSS growth from the end of the first minute (after warm-up) to the end."""
    from lipsync_studio.io.audio import load_audio
    from lipsync_studio.io.audio_device import BLOCK_FRAMES, rescan_devices
    from lipsync_studio.io.live_out import StreamTarget, open_sender
    from lipsync_studio.resources import demo_audio_path

    demo = load_audio(demo_audio_path(), 16000)
    warm_up(pipeline)
    with null_sink():
        rescan_devices()
        receiver = VmcReceiver(log=False)
        sender = open_sender(StreamTarget(protocol="vmc", port=receiver.port), channel_names=pipeline.names)
        stream, stop, thread = start_microphone(pipeline, [sender], blocksize=BLOCK_FRAMES, wav=None)
        player = TimedPlayback(demo.samples, 16000, loop=True)
        player.start()
        rss = [_rss_mb()]
        load = [round(os.getloadavg()[0], 2)]
        start = time.monotonic()
        end = start + 60.0 * minutes
        while time.monotonic() < end:
            time.sleep(min(60.0, max(end - time.monotonic(), 0.0)))
            rss.append(_rss_mb())
            load.append(round(os.getloadavg()[0], 2))
            player.log.clear()  # only the live bench needs the callback times
            logger.info("soak: %.1f min, RSS %.1f MB", (time.monotonic() - start) / 60, rss[-1])
        player.stop()
        wall = time.monotonic() - start
        recorded = stream.recorder.frames_written / 16000 if stream.recorder is not None else 0.0
        blocks_dropped = stream.recorder.dropped_blocks if stream.recorder is not None else 0
        stop.set()
        thread.join(10)
        sender.close()
        time.sleep(0.5)
        receiver.close()
        status = stream.status()
    base = rss[1] if len(rss) > 2 else rss[0]
    growth = rss[-1] - base
    return {
        "soak": {
            "minutes": minutes,
            "wall_seconds": round(wall, 1),
            "recorded_seconds": round(recorded, 1),
            "input_xruns": status.xruns,
            "output_underflows": player.underflows,
            "frames_made": status.frames_made,
            "frames_sent": sender.frames_sent,
            "packets_sent": sender.packets_sent,
            "frames_dropped": sender.frames_dropped,
            "frames_received": receiver.applies,
            "frames_lost_on_loopback": sender.frames_sent - receiver.applies,
            "recorder_blocks_dropped": blocks_dropped,
            "queue_seconds": sender.queue_seconds,
            "longest_wait_seconds": round(sender.longest_wait_seconds, 3),
            "queue_frames": sender.queue_frames,
            "most_frames_waiting": sender.most_waiting,
            "receive_buffer_bytes": receiver.receive_buffer,
            "load_average_per_minute": load,
            "rss_mb_per_minute": [round(r, 1) for r in rss],
        },
        "soak_rss_growth_mb": round(growth, 1),
        "soak_targets": {
            "rss_growth_mb": [round(growth, 1), SOAK_RSS_TARGET_MB],
            "frames_dropped": [sender.frames_dropped, 0],
            "frames_made_not_received": [status.frames_made - receiver.applies, 0],
        },
    }
