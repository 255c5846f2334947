"""The virtual environment: wall geometry, contact and the desired wall force (Eq. 1)."""
