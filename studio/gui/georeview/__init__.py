"""The geometry & sync review (issue 9 §3): widgets bound to :class:`studio.app.geo_review.GeoReviewModel`."""
