"""The packaged experiments: launch files installed as ``passive_haptics.launch``.

``phd launch NAME`` runs ``NAME.toml`` of this directory (``phd launch --list`` lists them),
``phd init DIR`` copies the whole tree into a directory to edit. Included files (``devices/``,
``devices/faults/``, ``fig7/``, ``viz/``) are found relative to the including file, here as in
the repository. No Python code lives here; this file only makes the directory a package, so
that an editable install and a wheel find it the same way.
"""
