"""The baseline's GL passes: :mod:`.depth` (a shadow map a cascade, before the G-buffer) and
:mod:`.shade` (over the shared G-buffer)."""
