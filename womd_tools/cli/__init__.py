"""The ``womd-prep`` command line."""
