"""The environment of a batch's local worker processes, set before their numerical libraries load.

This module imports nothing heavy: a spawned worker unpickles its initializer (this module's
function) first, and only then the task, whose imports load numpy and Open3D.
"""

from __future__ import annotations

import os

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


def single_threaded_worker() -> None:
    """A worker's numerical libraries run on one thread: with one worker a core, threads of their
    own only oversubscribe the cores."""
    for name in THREAD_VARIABLES:
        os.environ[name] = "1"


def one_core_worker() -> None:
    """A single-threaded worker confined to one core (the first it may run on). Thread pools that no
    environment variable sizes (Open3D's TBB, Embree's raycasting) size themselves by the cores a
    process may use, so this is what each of N workers gets on N cores."""
    single_threaded_worker()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
