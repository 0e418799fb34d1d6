"""The processing engine: jobs on worker threads with progress and cancel. Imports no Qt."""

from .jobs import Cancelled, Engine, Job, JobContext, JobState, run_inline

__all__ = ["Cancelled", "Engine", "Job", "JobContext", "JobState", "run_inline"]
