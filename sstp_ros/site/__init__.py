"""``sstp site``: OpenSees's genericClient protocol in front of a PS (docs/opensees.md)."""
