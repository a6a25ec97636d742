"""Bad parameters: `lipsync convert` options out of range are one line and exit 2 and write
nothing, the configs refuse bad values, and the pipeline a history it has no GMM for."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from bad_input_helpers import Run, listing

from lipsync_studio.config import ConvertConfig, SolverConfig, TrainConfig
from lipsync_studio.errors import ParameterError
from lipsync_studio.pipeline import Pipeline

pytestmark = pytest.mark.usefixtures("bundled_model_read_once")


BAD_PARAMETERS: list[tuple[list[str], str]] = [
    (["--beta", "-1"], "beta"),
    (["--beta", "-0.001"], "beta"),
    (["--beta", "nan"], "beta"),
    (["--beta", "inf"], "beta"),
    (["--beta", "ten"], "--beta"),
    (["--r", "0"], "r must"),
    (["--r", "-0.2"], "r must"),
    (["--r", "nan"], "r must"),
    (["--r", "inf"], "r must"),
    (["--history", "0"], "history"),
    (["--history", "-3"], "history"),
    (["--history", "2"], "L=2"),
    (["--history", "1.5"], "--history"),
    (["--method", "bogus"], "--method"),
    (["--method", ""], "--method"),
    (["--solver", "magic"], "--solver"),
    (["--max-iter", "0"], "max_iter"),
    (["--fps", "29.97"], "--fps"),
    (["--fps", "0"], "--fps"),
    (["--fps", "-30"], "--fps"),
    (["--fps", "nan"], "--fps"),
    (["--fps", "inf"], "--fps"),
    (["--fps", "1000"], "--fps"),
]


@pytest.mark.parametrize(("args", "fragment"), BAD_PARAMETERS, ids=[" ".join(a) for a, _ in BAD_PARAMETERS])
def test_bad_convert_parameters(
    args: list[str], fragment: str, short_wav: Path, tmp_path: Path, cli: Callable[..., Run]
) -> None:
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    line = cli("convert", short_wav, "-o", out_dir / "w.json", *args).error_line("convert")
    assert fragment in line
    assert listing(out_dir) == set()


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda: SolverConfig(beta=-1.0), "beta"),
        (lambda: SolverConfig(beta=float("nan")), "beta"),
        (lambda: SolverConfig(r=0.0), "r must"),
        (lambda: SolverConfig(r=-1.0), "r must"),
        (lambda: SolverConfig(max_iter=0), "max_iter"),
        (lambda: ConvertConfig(method="mmse"), "unknown method"),
        (lambda: ConvertConfig(history=0), "history"),
        (lambda: ConvertConfig(fps=float("nan")), "fps"),
        (lambda: ConvertConfig(fps=0.0), "fps"),
        (lambda: TrainConfig(history=0), "--history"),
        (lambda: TrainConfig(histories=(1, 0)), "history L"),
        (lambda: TrainConfig(methods=("proposed", "bogus")), "unknown method"),
        (lambda: TrainConfig(mixtures=0), "--mixtures"),
    ],
)
def test_configs_refuse_bad_values(make: Callable[[], object], fragment: str) -> None:
    with pytest.raises(ParameterError, match=fragment):
        make()


def test_pipeline_refuses_a_history_it_has_no_gmm_for(short_wav: Path, default_pipeline: Pipeline) -> None:
    with pytest.raises(ParameterError, match="L=4"):
        default_pipeline.convert_file(short_wav, ConvertConfig(history=4))
