"""Import and initialise Warp once, quietly (module-load lines only with WARPFLOW_VERBOSE=1)."""

from __future__ import annotations

import os


def init_warp():
    import warp as wp

    if not os.environ.get("WARPFLOW_VERBOSE"):
        wp.config.log_level = wp.LOG_WARNING
    wp.init()
    return wp
