"""File digests for the pipeline's keys: the cache lives in :mod:`studio.session.digests`, below the
calibration, whose measurement cache (:mod:`studio.calibration.cache`) keys on the same digests."""

from studio.session.digests import CACHE, DigestCache, sha256_file

__all__ = ["CACHE", "DigestCache", "sha256_file"]
