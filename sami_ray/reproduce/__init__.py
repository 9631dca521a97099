"""`sami-ray reproduce`: put one of the paper's claims to the test: its sweep, the zero-shot evaluation
and the report.

    sami-ray reproduce --claim generalisation --budget small [--address auto] [--commit]

Claims: ``generalisation`` (the Sa-methods beat their bases zero-shot, most on the extreme split),
``one-skill`` (no loss on Hopper, where one skill suffices), ``small-k`` (SaTESAC keeps its return at
small K where CCM degrades), ``skills`` (SaCCM finds distinct skills on Fetch push-or-pick).
Budgets: ``small`` (a 2-core machine: about an hour each for generalisation and small-k, several
hours for one-skill and skills, docs/results.md), ``medium`` (400,000 env steps a run, 5 seeds; its
100k and 200k checkpoints evaluated too, with fewer episodes, for the gap's trend), ``paper`` (the reference
scale, for a cluster with GPU learners), ``smoke`` (minutes: the small grid with one seed and tiny
runs, each trial in one process (``runtime.backend=inprocess``) and a report without embedding figures,
to check the pipeline).

Steps, all through the project's commands: ``sami-ray sweep --grid configs/reproduction/<claim>-<budget>.yaml``
(a Tune experiment under ``<root>/<claim>-<budget>/``; the same command again continues it), then
``sami-ray eval`` of each run as soon as it finishes, then ``sami-ray report``. The output folder
(default ``results/reproduction/<claim>/<budget>/``) holds report.md (tables, tests, figures and the claim's
verdict), index.parquet (one row per run with its zero-shot scores), configs/ (the sweep file
and every run's config) and runs/ (each evaluated run's small files and episode returns, no checkpoint,
replay or loss). It is rewritten after each finished run, and with ``--commit`` committed to git each
time, so nothing finished is lost if the machine goes away mid-sweep; in a later sitting the sweep
copies the kept runs in (``sami-ray sweep --reuse``) and trains only the missing ones.

Modules: ``claims`` (the claims, budgets and sweep files), ``verdicts`` (each claim's rule over the
report's numbers), ``children`` (the project's commands and git, run as child processes), ``sitting``
(one finished run's evaluation and kept files), ``publish`` (report, index, configs and verdict),
``running`` (the sweep followed to its end, resumable) and ``command`` (the subcommand's arguments).
"""
