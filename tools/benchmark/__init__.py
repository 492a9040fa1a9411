"""`make bench` in modules: common (configurations, timing), one module per method (ours,
mitsuba, cycles, eevee, viewport, objects), workers (the worker processes' dispatch), runner
(the parent: runs the workers and scores their images) and report (what it writes).
tools/bench.py is the command line."""
