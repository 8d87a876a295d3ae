"""The speed and memory targets: ``python -m bench`` runs them all and prints one JSON object
with the key names the issues give (see :mod:`bench.__main__`)."""
