"""Multi-stage runs built from the library's stages (e.g. ``ursafe evaluate``:
:mod:`ursafe.workflows.evaluate`)."""
