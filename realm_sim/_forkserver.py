"""Imported by the speech generator's fork server only (`speech.fresh_process_pool`), never elsewhere.

It imports the benchmark generator once for every worker forked from the server, and points the
server's stderr (so its workers') at /dev/null: a worker's failure reaches the parent as the task's
exception, while a worker still being forked when the parent is interrupted would otherwise print a
traceback after the parent's one-line message.
"""

import os

from realm_sim.data import synth  # noqa: F401 (preloaded: its import, scipy's above all, costs more than a clip)

os.dup2(os.open(os.devnull, os.O_WRONLY), 2)
