"""What results say: statistics over seeds, verdicts on the paper's claims, reports, figures, videos.

:mod:`.stats` (final performance, intervals, probability of improvement), :mod:`.report`
and :mod:`.report_figures` (a report from runs or results folders), :mod:`.verdicts` (a
verdict per claim), :mod:`.plot` (a run's curves), :mod:`.video` (an episode as a file).

May import: :mod:`vmap_cli.experiment`, :mod:`vmap_cli.store`, ``agents``, ``envs``.
"""
