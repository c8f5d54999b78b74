"""Recording and viewing: MCAP logs of replays for Foxglove (what they hold ``log_format``,
written by ``logs``, read back by ``log_reader`` through ``mcap_reader``), offscreen rendering to
video (``rendering``, its camera ``framing``, its files ``video_files``, the OpenGL backend chosen
by ``gl``) and playback of a log from its contents alone (``playback``, ``portable_model``).

Imports the analytic core and :mod:`capaman_sim.simulation`; foxglove-sdk, mcap and imageio are
imported only where they are used.
"""
