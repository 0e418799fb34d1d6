"""The hemoglobin-map inspector panel."""
