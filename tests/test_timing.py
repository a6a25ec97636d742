"""The one frame-count rule and the one resampler of a (T, C) track onto a time grid, on tracks
whose interpolated values are known: linear ramps, held ends, missing frames."""

from __future__ import annotations

import numpy as np
import pytest

from lipsync_studio.core.timing import frame_times, interpolate_track, resample


@pytest.mark.parametrize(
    ("seconds", "fps", "count"), [(2.978, 24.0, 71), (2.978, 100.0, 298), (1.0, 60.0, 60), (0.001, 30.0, 1)]
)
def test_seconds_of_media_make_round_seconds_times_fps_frames(seconds: float, fps: float, count: int) -> None:
    times = frame_times(seconds, fps)
    assert len(times) == count
    np.testing.assert_allclose(times, np.arange(count) / fps)


def test_resample_follows_a_ramp_on_uneven_source_times_and_holds_the_ends(rng: np.random.Generator) -> None:
    source = np.sort(rng.uniform(0.1, 2.0, 40))
    values = np.stack([3.0 * source - 1.0, -source], axis=1)
    times = np.linspace(0.0, 2.5, 101)
    out = resample(values, source, times)
    inside = (times >= source[0]) & (times <= source[-1])
    np.testing.assert_allclose(out[inside, 0], 3.0 * times[inside] - 1.0, atol=1e-12)
    np.testing.assert_allclose(out[inside, 1], -times[inside], atol=1e-12)
    before, after = times < source[0], times > source[-1]
    np.testing.assert_array_equal(out[before], np.repeat(values[:1], before.sum(), axis=0))
    np.testing.assert_array_equal(out[after], np.repeat(values[-1:], after.sum(), axis=0))


def test_resample_of_one_frame_holds_it_and_of_none_is_missing() -> None:
    times = np.array([0.0, 0.5, 1.0])
    np.testing.assert_array_equal(resample(np.array([[0.3, 0.7]]), np.array([0.2]), times), [[0.3, 0.7]] * 3)
    assert np.isnan(resample(np.zeros((0, 2)), np.zeros(0), times)).all()


def test_a_track_is_interpolated_only_between_two_valid_frames_inside_it() -> None:
    values = np.array([[0.0], [np.nan], [2.0], [3.0]])
    valid = np.isfinite(values[:, 0])
    out, mask = interpolate_track(values, 1.0, valid, np.array([-0.5, 0.5, 2.0, 2.25, 2.5, 3.0, 3.5]))
    np.testing.assert_array_equal(mask, [False, False, True, True, True, True, False])
    np.testing.assert_allclose(out[mask, 0], [2.0, 2.25, 2.5, 3.0])
    assert np.isnan(out[~mask]).all()
    # the same rule as resample where every frame is valid
    ramp = np.arange(5.0)[:, None] * 0.5
    times = np.linspace(0.0, 0.4, 17)
    out, mask = interpolate_track(ramp, 10.0, np.ones(5, dtype=bool), times)
    assert mask.all()
    np.testing.assert_allclose(out, resample(ramp, np.arange(5) / 10.0, times), atol=1e-15)
