"""Tissue geometry (docs/theory.md §3): from micrographs (segmentation) or grown in silico, in one format."""
