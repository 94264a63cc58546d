"""Celery app and tasks: the queue shell around the core (``armature``).

BLAS/OpenMP thread counts are pinned here, before numpy can be imported, so that several
prefork children on a small machine do not oversubscribe its cores (ARMATURE_WORKER_THREADS,
default 1).
"""

import os

_threads = os.environ.get("ARMATURE_WORKER_THREADS", "1")
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
             "NUMEXPR_NUM_THREADS", "VECLIB_MAXIMUM_THREADS"):
    os.environ.setdefault(_var, _threads)
