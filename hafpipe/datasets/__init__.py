"""Readers of the public data-set layouts (directories, not single files)."""
