"""Everything that measures the product or pictures it for the docs, kept out of it.

``lipsync bench`` (``command``) and the figures it reports: conversion and streaming
(``conversion``), the blendshape solvers (``solver``), off-screen rendering (``render``), the
exporters (``export``), batches (``batch``), tracking (``track``), the live path end to end
(``live``, on the rig of ``live_rig``) and the window's event loop (``gui``). The probes that need
the real window run it in a child process with a display of their own (``stall_probe``,
``new_speaker_probe``, ``live_probe``). ``rigs`` starts the private Xvfb and PulseAudio that the
benchmarks and the tests use; ``gallery`` and ``contact_sheet`` render the pictures in docs/.

Nothing the app or the other commands run imports this package (an import-linter contract).
"""
