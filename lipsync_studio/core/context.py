"""Acoustic context: each frame's features with its neighbours', reduced by PCA.

A frame of MFCCs says little about a plosive's closure or a vowel's onset that the frames
around it do not say better. ``AcousticContext`` stacks the (normalised) frame t with the P
frames before it and the D frames after it,

    s_t = [z_t; z_{t-1}; ...; z_{t-P}; z_{t+1}; ...; z_{t+D}]        [shape=((1 + P + D) n,)]

and projects the stack onto its first q principal axes, x_t = W^T (s_t - mu) [shape=(q,)],
which the GMMs then see in place of z_t. Frames before the first repeat the first frame and
frames after the last repeat the last, the same start rule as eq. 11's history. With D = 0 it
is causal and ``step`` gives, frame by frame, what ``__call__`` gives for the whole sequence;
D > 0 looks D frames (D x 10 ms) ahead, for offline conversion.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lipsync_studio.errors import ParameterError

CONTEXT_BLOCK = 30000
"""Frames (5 minutes) ``AcousticContext`` projects at a time, bounding the memory of long inputs."""


@dataclass(frozen=True)
class AcousticContext:
    """The stacking and its PCA projection, fitted by ``fit``.

    Attributes
    ----------
    past : P, frames before t in the stack
    ahead : D, frames after t in the stack
    mean : np.ndarray [shape=((1 + P + D) n,)], mu
    basis : np.ndarray [shape=((1 + P + D) n, q)], W (orthonormal columns)
    """

    past: int
    ahead: int
    mean: np.ndarray
    basis: np.ndarray

    @property
    def n_inputs(self) -> int:
        """n, the width of one frame of features."""
        return self.basis.shape[0] // (1 + self.past + self.ahead)

    @property
    def dims(self) -> int:
        """q, the width of the projected features."""
        return self.basis.shape[1]

    @classmethod
    def fit(cls, sequences: list[np.ndarray], *, past: int, ahead: int, dims: int) -> AcousticContext:
        """PCA of the stacks of every frame of ``sequences`` [each shape=(T_i, n)]."""
        if past < 0 or ahead < 0:
            raise ParameterError(f"context frames must be 0 or more, got past={past}, ahead={ahead}")
        n = sequences[0].shape[1]
        width = (1 + past + ahead) * n
        if not 1 <= dims <= width:
            raise ParameterError(f"context dims must be between 1 and {width} for this stack, got {dims}")
        stacks = np.vstack([stack(z, past=past, ahead=ahead) for z in sequences])
        mean = stacks.mean(axis=0)
        # Eigenvectors of the stack covariance, largest first; the sign is fixed for reproducibility.
        _, vectors = np.linalg.eigh(np.cov(stacks - mean, rowvar=False))
        basis = vectors[:, ::-1][:, :dims]
        basis = basis * np.where(basis[np.abs(basis).argmax(axis=0), np.arange(dims)] < 0, -1.0, 1.0)
        return cls(past, ahead, mean, np.ascontiguousarray(basis))

    def __call__(self, z: np.ndarray) -> np.ndarray:
        """One whole sequence: [shape=(T, n)] -> [shape=(T, q)].

        Worked through in blocks of ``CONTEXT_BLOCK`` frames, each stacked with the P frames
        before it and the D after it, so an hour of frames needs memory for the output only
        (the whole stack of an hour is 190 MB).
        """
        z = np.asarray(z, dtype=np.float64)
        t = z.shape[0]
        out = np.empty((t, self.dims))
        for start in range(0, t, CONTEXT_BLOCK):
            stop = min(start + CONTEXT_BLOCK, t)
            lo, hi = max(start - self.past, 0), min(stop + self.ahead, t)
            s = stack(z[lo:hi], past=self.past, ahead=self.ahead)[start - lo : stop - lo]
            s -= self.mean
            out[start:stop] = s @ self.basis
        return out

    def streaming(self) -> StreamingContext:
        """A frame-by-frame projector (causal contexts only)."""
        if self.ahead:
            raise ParameterError(
                f"this model looks {self.ahead} frames ahead ({10 * self.ahead} ms at 100 frames/s), "
                "so it converts whole files only; live conversion needs a model trained with "
                "no look-ahead (`lipsync train --context-ahead 0`)"
            )
        return StreamingContext(self)


def stack(z: np.ndarray, *, past: int, ahead: int) -> np.ndarray:
    """s_t for every t: [shape=(T, n)] -> [shape=(T, (1 + past + ahead) n)], edges repeated."""
    t = z.shape[0]
    padded = np.concatenate([np.repeat(z[:1], past, axis=0), z, np.repeat(z[-1:], ahead, axis=0)])
    offsets = [0, *range(-1, -past - 1, -1), *range(1, ahead + 1)]
    return np.hstack([padded[past + k : past + k + t] for k in offsets])


class StreamingContext:
    """``AcousticContext`` one frame at a time, for D = 0: the stack s_t kept and shifted."""

    def __init__(self, context: AcousticContext) -> None:
        self.context = context
        self._offset = context.mean @ context.basis
        self.reset()

    def reset(self) -> None:
        """Forget the past: the next frame starts a new utterance."""
        self._stack: np.ndarray | None = None

    def step(self, frame: np.ndarray) -> np.ndarray:
        """[shape=(n,)] -> [shape=(q,)], as ``AcousticContext`` gives for the sequence so far."""
        z = np.asarray(frame, dtype=np.float64).reshape(-1)
        n = z.shape[0]
        if self._stack is None:
            # Frames before the first repeat it.
            self._stack = np.tile(z, 1 + self.context.past)
        else:
            self._stack[n:] = self._stack[:-n].copy()
            self._stack[:n] = z
        return np.asarray(self._stack @ self.context.basis - self._offset)
