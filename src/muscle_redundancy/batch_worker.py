"""Set-up of the batch's own local Dask worker processes: a Dask preload (``dask_setup`` runs
in each worker process as it starts, in a worker its nanny restarts too).

Ctrl-C in a terminal sends SIGINT to the whole process group: the batch (the driver) and its
local workers alike. The driver handles it: it cancels the trials, stops the workers and
writes the summary. A worker left to Python's default handler raised KeyboardInterrupt in its
event loop, which printed about 30 lines of traceback (``CancelledError`` ...
``KeyboardInterrupt``) on the user's terminal, while the trial's thread went on solving
anyway. So a worker takes no action on SIGINT: it stops, quietly, when the driver closes the
cluster (a trial still running by then is cut short).

This module is imported by the workers before anything else of the package: keep it small.
"""

from __future__ import annotations

import signal
import threading


def _leave_the_interrupt_to_the_driver(signum, frame) -> None:
    """SIGINT in a worker: nothing to do here (the driver got it too, and stops the workers).

    A Python handler, not ``SIG_IGN``: processes the worker starts (the OpenSim muscle
    analysis) get the default disposition back when they start their program, as a terminal's
    processes have, where an ignored signal would stay ignored in them."""


def dask_setup(worker) -> None:
    """Dask preload hook: the worker process leaves SIGINT to the batch's driver.

    Signal handlers can only be set from a process's main thread, where a worker started by
    a nanny runs its event loop; a worker running inside the driver's process (threads, no
    processes of its own) is left alone."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, _leave_the_interrupt_to_the_driver)
