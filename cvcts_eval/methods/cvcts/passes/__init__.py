"""CVCTS's GL passes: :mod:`.voxelize` (every cascade, before the G-buffer; the sparse format's
storage is :mod:`.brick_table`) and :mod:`.cone_trace` (over the shared G-buffer)."""
