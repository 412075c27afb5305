"""C hot paths of the controller, compiled into the user cache (controller.compiled.cache)."""
