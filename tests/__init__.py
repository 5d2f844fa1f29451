"""The dolfdens test suite; its folders mirror the package's (README, "Layout")."""
