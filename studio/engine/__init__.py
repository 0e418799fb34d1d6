"""The processing engine: jobs on worker threads with progress and cancel. Imports no Qt."""

from .jobs import Cancelled, Engine, Job, JobContext, JobState, run_inline
from .progress import CancelOnly, NullProgress, Progress, as_progress

__all__ = ["Cancelled", "Engine", "Job", "JobContext", "JobState", "run_inline", "Progress", "NullProgress", "CancelOnly", "as_progress"]
