"""ROS-free SSTP engine: Kriging surrogates, normalised expected improvement, the protocol loop.

Names are loaded on first use (PEP 562): ``sstp_ros.protocol.rules``, which a launcher needs
to validate a campaign, must not pull scikit-learn and scipy.stats in with the package.
"""

from importlib import import_module

_WHERE = {"SSTP": "sstp", "ProtocolResult": "sstp", "run_protocol": "sstp",
          "Kriging": "kriging", "log_normalised_ei": "acquisition",
          "maximise_ei": "acquisition", "sample": "design"}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> object:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_WHERE[name]}"), name)
