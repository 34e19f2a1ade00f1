"""What every shadow method shares on the GPU; with the methods' own passes
(``cvcts_eval/methods/<name>/passes/``), the only code that imports moderngl.

``context.py`` is the only place a context is created; ``program.py`` loads the shaders of the
top-level ``shaders/`` folder; ``geometry.py`` the scene buffers, ``gbuffer.py`` the shared
G-buffer, ``tile_queue.py`` the triangle-parallel compute passes' queue, ``timing.py`` the timer
queries and ``frame.py`` (:class:`~.frame.FrameRenderer`) one frame of the G-buffer and the
methods the registry names.
"""
