"""Which shape key takes which channel, by name, the way Lipsync Studio's exporters match them.

A shape key takes a channel (a column of a weight track, or a name in a VMC frame) when:

1. the names are equal;
2. else they are one name in another casing or separator style: ``jawOpen``, ``JawOpen``,
   ``jaw_open`` and ``JAW-OPEN`` all fold to ``jawopen``, and a last word ``L``/``R`` (after a
   separator, or a capital after a small letter: ``mouthSmile_L``, ``mouthSmile.L``,
   ``mouthSmileL``) is the side ``left``/``right``, so ``mouthSmile_L`` is ``mouthSmileLeft``;
3. else they stand for the same ARKit name: a side of a shape ARKit has once (``browInnerUp_L``,
   ``cheekPuff_R``) is that shape, so an ARKit ``browInnerUp`` key takes the mean of a head's
   ``browInnerUp_L`` and ``browInnerUp_R``, and each of those keys takes an ARKit
   ``browInnerUp`` channel.

Several channels on one key are merged by their mean, as the exporters merge them.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

_SIDE = re.compile(r"(?:[\W_]+([LlRr])|(?<=[a-z0-9])([LR]))$")
_SIDES = ("left", "right")


def fold(name: str) -> str:
    """``name`` without case or separators, its last-word side spelt out (``mouthsmileleft``)."""
    side = ""
    found = _SIDE.search(name)
    if found and found.start() > 0:
        letter = (found.group(1) or found.group(2)).lower()
        side = "left" if letter == "l" else "right"
        name = name[: found.start()]
    return "".join(c for c in name.casefold() if c.isalnum()) + side


class ArkitNames:
    """The ARKit name any spelling of a channel stands for.

    Parameters
    ----------
    names : the 52 ARKit names (``product.PRODUCT.arkit_names``)
    """

    def __init__(self, names: Iterable[str]) -> None:
        self._by_fold = {fold(n): n for n in names}

    def __call__(self, name: str) -> str | None:
        """The ARKit name ``name`` stands for (``browInnerUp_L`` -> ``browInnerUp``), or None."""
        folded = fold(name)
        if folded in self._by_fold:
            return self._by_fold[folded]
        for side in _SIDES:
            base = folded[: -len(side)]
            if folded.endswith(side) and base in self._by_fold:
                return self._by_fold[base]
        return None


@dataclass(frozen=True)
class Match:
    """Shape keys and the channels that drive them.

    Attributes
    ----------
    sources : key name -> the indices of the channels whose mean it takes, for every key that
        matched, in the keys' order
    unmatched : the channels no key took, in the channels' order
    """

    sources: dict[str, tuple[int, ...]]
    unmatched: tuple[str, ...]

    def values(self, frame: Sequence[float]) -> dict[str, float]:
        """Each matched key's value for one frame of channel values [len C]."""
        return {key: sum(frame[i] for i in cols) / len(cols) for key, cols in self.sources.items()}


def match(keys: Sequence[str], channels: Sequence[str], arkit: ArkitNames) -> Match:
    """Match shape keys to channels (see the module docstring for the rule).

    Parameters
    ----------
    keys : the mesh's shape key names, its reference key left out
    channels : the channel names [len C]
    arkit : the ARKit vocabulary

    Returns
    -------
    Match
    """
    exact = {c: i for i, c in enumerate(channels)}
    folds: dict[str, list[int]] = {}
    arkits: dict[str, list[int]] = {}
    for i, c in enumerate(channels):
        if fold(c):
            folds.setdefault(fold(c), []).append(i)
        a = arkit(c)
        if a is not None:
            arkits.setdefault(a, []).append(i)
    sources: dict[str, tuple[int, ...]] = {}
    for key in keys:
        if key in exact:
            sources[key] = (exact[key],)
        elif fold(key) in folds:
            sources[key] = tuple(folds[fold(key)])
        else:
            a = arkit(key)
            if a is not None and a in arkits:
                sources[key] = tuple(arkits[a])
    taken = {i for cols in sources.values() for i in cols}
    return Match(sources=sources, unmatched=tuple(c for i, c in enumerate(channels) if i not in taken))


def could_match(key: str, arkit: ArkitNames, names: Iterable[str] = ()) -> bool:
    """Whether a key called ``key`` can take a channel of an ARKit-named head, or one of ``names``
    (a name map's targets), before any track exists."""
    given = tuple(names)
    return arkit(key) is not None or key in given or fold(key) in {fold(n) for n in given}
