"""The VMC protocol (Virtual Motion Capture, OSC over UDP, spec V3.1): blendshape frames.

Each frame is one ``/VMC/Ext/Blend/Val`` message per blendshape, with two arguments, the name
(OSC string) and the value (OSC float32), followed by one ``/VMC/Ext/Blend/Apply`` message with
no arguments, which tells the receiver to show the values it has gathered. Bundled, the frame is
one OSC bundle (time tag "immediately") holding those messages in that order; unbundled, each
message is a datagram of its own, sent in that order, for receivers that reject bundles.

The names are the ARKit "perfect sync" names the head's channels map to, spelt in the casing
the receiver expects, or the VRM 0.x presets A, I, U, E, O and Blink (``names.VRM_PRESETS``).

OSC is built by ``python-osc``'s message and bundle builders. Building a whole frame with them
costs more than converting it (each build parses its own output back; docs/measurements.md),
so :meth:`VmcEncoder.datagrams` has the builders lay out a frame once and then
writes only each frame's values into it, with python-osc's own float writer. The constructor
checks that layout against a full build with other values, and ``packets`` (the builders, every
frame) stays as the reference the tests compare it with byte for byte.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder
from pythonosc.parsing.osc_types import write_float

from lipsync_studio.io.live_out.names import ArkitMix, cased, vrm_matrix

logger = logging.getLogger(__name__)

BLEND_VAL = "/VMC/Ext/Blend/Val"
BLEND_APPLY = "/VMC/Ext/Blend/Apply"
_FLOAT_BYTES = 4


class VmcEncoder:
    """One frame of head weights -> the OSC packets of one VMC frame.

    Parameters
    ----------
    channel_names : the head's channels, [len C]
    casing : "arkit", "pascal" or "lower"
    vrm_presets : send A/I/U/E/O/Blink instead of the ARKit names
    bundled : one bundle per frame, or one datagram per message

    Attributes
    ----------
    names : the blendshape names sent, in the order sent
    """

    def __init__(
        self, channel_names: Sequence[str], *, casing: str, vrm_presets: bool, bundled: bool
    ) -> None:
        mix = ArkitMix(channel_names)
        if vrm_presets:
            self.names, self._matrix = vrm_matrix(mix)
        else:
            self.names = tuple(cased(n, casing) for n in mix.names)
            self._matrix = mix.matrix
        self.bundled = bundled
        self._apply = OscMessageBuilder(address=BLEND_APPLY).build()
        self._pieces: list[bytes] | None = None
        self._tail = b""
        self._pieces, self._tail = self._layout()

    def values(self, weights: np.ndarray) -> np.ndarray:
        """The values sent for ``names`` [shape=(len(names),)], in [0, 1]."""
        return np.clip(self._matrix @ weights, 0.0, 1.0)

    def packets(self, weights: np.ndarray) -> list[OscBundle | OscMessage]:
        """The frame for head weights [shape=(C,)], built by python-osc: one bundle, or the
        messages in order."""
        return self._built(self.values(weights).tolist())

    def datagrams(self, weights: np.ndarray) -> list[bytes]:
        """The same frame as ``packets``, as the datagrams to send, byte for byte."""
        return self._written(self.values(weights).tolist())

    def _messages(self, values: Sequence[float]) -> list[OscMessage]:
        messages = []
        for name, value in zip(self.names, values, strict=True):
            builder = OscMessageBuilder(address=BLEND_VAL)
            builder.add_arg(name, OscMessageBuilder.ARG_TYPE_STRING)
            builder.add_arg(value, OscMessageBuilder.ARG_TYPE_FLOAT)
            messages.append(builder.build())
        messages.append(self._apply)
        return messages

    def _built(self, values: Sequence[float]) -> list[OscBundle | OscMessage]:
        messages = self._messages(values)
        if not self.bundled:
            out: list[OscBundle | OscMessage] = list(messages)
            return out
        bundle = OscBundleBuilder(IMMEDIATELY)
        for message in messages:
            bundle.add_content(message)
        return [bundle.build()]

    def _written(self, values: Sequence[float]) -> list[bytes]:
        if self._pieces is None:
            return [p.dgram for p in self._built(values)]
        floats = [write_float(v) for v in values]
        if not self.bundled:
            return [piece + f for piece, f in zip(self._pieces, floats, strict=True)] + [self._tail]
        parts: list[bytes] = []
        for piece, f in zip(self._pieces, floats, strict=True):
            parts += (piece, f)
        parts.append(self._tail)
        return [b"".join(parts)]

    def _layout(self) -> tuple[list[bytes] | None, bytes]:
        """The bytes around each value, cut from a python-osc build of a frame of zeros: each
        Val message ends with its float argument, and a bundle's elements (a size, then the
        message) follow its header end to end. None if a build with other values disagrees."""
        zeros = [0.0] * len(self.names)
        messages = [m.dgram for m in self._messages(zeros)]
        pieces = [m[:-_FLOAT_BYTES] for m in messages[:-1]]
        tail = messages[-1]
        if self.bundled:
            dgram = self._built(zeros)[0].dgram
            at = len(dgram) - sum(4 + len(m) for m in messages)
            header, pieces = dgram[:at], []
            for m in messages[:-1]:
                pieces.append(dgram[at : at + 4 + len(m) - _FLOAT_BYTES])
                at += 4 + len(m)
            pieces[0] = header + pieces[0]
            tail = dgram[at:]
        self._pieces, self._tail = pieces, tail
        probe = np.linspace(0.05, 0.95, len(self.names)).tolist()
        if self._written(probe) != [p.dgram for p in self._built(probe)]:
            logger.warning("python-osc lays out VMC frames unexpectedly; building every frame in full")
            return None, tail
        return pieces, tail
