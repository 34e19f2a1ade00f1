"""One measured run: frames drawn by the protocol, and the record they make. No command here.

* :mod:`.frames` -- :func:`~.frames.run_methods`: one scene, any methods in the same frames by
  the scene's ``[timing]`` protocol, every buffer read back once.
* :mod:`.record` -- :func:`~.record.run_record`: one method's run as a
  :class:`~cvcts_eval.records.RunRecord`; ``timings.json``.

Above them: :mod:`cvcts_eval.compare` scores a frame against Embree, :mod:`cvcts_eval.points`
runs one sweep point; the ``render`` and ``compare`` commands write what these return.
Import from the module that answers (``from cvcts_eval.runs.frames import run_methods``); this
package re-exports nothing.
"""
