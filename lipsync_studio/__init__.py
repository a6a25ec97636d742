"""Lipsync Studio: real-time speech-driven facial animation.

Implements Luo, Yu and Wang, "Synthesizing real-time speech-driven facial animation"
(ICASSP 2014): MFCC features, GMM audio-to-visual conversion (conventional MMSE, the
paper's Markov method, and Toda's trajectory GMM as a baseline), and blendshape weights.
"""

__version__ = "0.1.0"
