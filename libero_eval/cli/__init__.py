"""The harness's console commands: ``vla-eval`` (``evaluate``) and ``vla-report`` (``report``)."""
