"""The one report-and-cancel path of the operators: a progress bar around the work, and a
RenderFailed or OSError turned into one ERROR report (background mode raises it as a
RuntimeError with that text), never a traceback."""
from . import pipeline


def run_reported(op, context, work, write_error="cannot write"):
    """(True, work(progress)) on success; (False, None) after an ERROR report.
    progress(fraction) moves the window manager's progress bar."""
    wm = context.window_manager
    wm.progress_begin(0, 100)
    try:
        return True, work(lambda fraction: wm.progress_update(int(100 * fraction)))
    except pipeline.RenderFailed as exc:
        op.report({"ERROR"}, f"Glossy Planes: {exc}")
    except OSError as exc:
        op.report({"ERROR"}, f"Glossy Planes: {write_error}: {exc.strerror or exc}")
    finally:
        wm.progress_end()
    return False, None
