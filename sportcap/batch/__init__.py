"""Batch processing: many logs through `sportcap process`, on this machine or a Ray cluster.

sportcap.batch.manifest reads and checks the list of logs; sportcap.batch.job runs one log in a
worker (staged, then renamed into place, with the key a rerun skips it by); sportcap.batch.engines
runs the jobs (a process pool, or Ray tasks); sportcap.batch.progress shows them and writes
batch.json and batch.csv; sportcap.batch.run drives it all. docs/batch.md describes the whole.
"""

from sportcap.batch.manifest import Entry, ManifestError, load_manifest
from sportcap.batch.run import BatchOptions, run_batch

__all__ = ["BatchOptions", "Entry", "ManifestError", "load_manifest", "run_batch"]
