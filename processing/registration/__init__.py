"""Registration: the scan views' camera poses in ``base`` and the merged body surface."""
