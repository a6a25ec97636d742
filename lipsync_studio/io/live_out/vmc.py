"""The VMC protocol (Virtual Motion Capture, OSC over UDP, spec V3.1): blendshape frames.

Each frame is one ``/VMC/Ext/Blend/Val`` message per blendshape, with two arguments, the name
(OSC string) and the value (OSC float32), followed by one ``/VMC/Ext/Blend/Apply`` message with
no arguments, which tells the receiver to show the values it has gathered. Bundled, the frame is
one OSC bundle (time tag "immediately") holding those messages in that order; unbundled, each
message is a datagram of its own, sent in that order, for receivers that reject bundles.

The names are the ARKit "perfect sync" names the head's channels map to, spelt in the casing
the receiver expects, or the VRM 0.x presets A, I, U, E, O and Blink (``names.VRM_PRESETS``).
OSC is built with ``python-osc``'s builders, not by hand.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
from pythonosc.osc_message import OscMessage
from pythonosc.osc_message_builder import OscMessageBuilder

from lipsync_studio.io.live_out.names import ArkitMix, cased, vrm_matrix

BLEND_VAL = "/VMC/Ext/Blend/Val"
BLEND_APPLY = "/VMC/Ext/Blend/Apply"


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

    def values(self, weights: np.ndarray) -> np.ndarray:
        """The values sent for ``names`` [shape=(len(names),)], in [0, 1]."""
        return np.clip(self._matrix @ weights, 0.0, 1.0)

    def packets(self, weights: np.ndarray) -> list[OscBundle | OscMessage]:
        """The frame for head weights [shape=(C,)]: one bundle, or the messages in order."""
        messages: list[OscBundle | OscMessage] = []
        for name, value in zip(self.names, self.values(weights).tolist(), strict=True):
            builder = OscMessageBuilder(address=BLEND_VAL)
            builder.add_arg(name, OscMessageBuilder.ARG_TYPE_STRING)
            builder.add_arg(value, OscMessageBuilder.ARG_TYPE_FLOAT)
            messages.append(builder.build())
        messages.append(self._apply)
        if not self.bundled:
            return messages
        bundle = OscBundleBuilder(IMMEDIATELY)
        for message in messages:
            bundle.add_content(message)
        return [bundle.build()]
