"""Everything that touches OpenGL. The only package that imports moderngl.

``context.py`` is the only place a context is created; each pass is a module with its own shader
files and a small settings dataclass; ``pipeline.py`` wires the passes together.
"""
