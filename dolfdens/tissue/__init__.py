"""Tissue geometry (SPEC §3): from micrographs (segmentation) or grown in silico, in one format."""
