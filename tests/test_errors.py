"""One exception tree: every error class the package defines is in ``lipsync_studio.errors``, and
an error a child process reports comes back in the parent as its own class."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

import lipsync_studio
from lipsync_studio import errors
from lipsync_studio.pipeline.child_job import raise_child_error


def _subclasses(cls: type) -> set[type]:
    out: set[type] = set()
    sub: type
    for sub in cls.__subclasses__():
        out |= {sub} | _subclasses(sub)
    return out


def test_every_error_class_of_the_package_is_in_errors() -> None:
    for module in pkgutil.walk_packages(lipsync_studio.__path__, "lipsync_studio."):
        if not module.name.endswith(".__main__"):  # those run a command
            importlib.import_module(module.name)
    ours = {c for c in _subclasses(Exception) if c.__module__.startswith("lipsync_studio.")}
    assert ours, "the package defines its errors"
    assert {c.__module__ for c in ours} == {"lipsync_studio.errors"}, sorted(
        f"{c.__module__}.{c.__name__}" for c in ours if c.__module__ != "lipsync_studio.errors"
    )


@pytest.mark.parametrize(
    ("kind", "expected"),
    [
        ("VideoFileError", errors.VideoFileError),
        ("SpeakerCancelled", errors.SpeakerCancelled),
        ("RetrainCancelled", errors.RetrainCancelled),
        ("HeadError", errors.HeadError),
        ("KeyError", errors.LipsyncError),
        ("error_class", errors.LipsyncError),
        ("", errors.LipsyncError),
    ],
)
def test_a_child_s_error_is_raised_as_its_class(kind: str, expected: type[errors.LipsyncError]) -> None:
    with pytest.raises(errors.LipsyncError, match="the video has no frames") as raised:
        raise_child_error({"error": "the video has no frames", "kind": kind})
    assert type(raised.value) is expected
    raise_child_error({"done": True})
