"""ROS-free SSTP engine: Kriging surrogates, normalised expected improvement, the protocol loop."""

from .acquisition import log_normalised_ei, maximise_ei
from .design import sample
from .kriging import Kriging
from .sstp import SSTP, ProtocolResult, run_protocol

__all__ = ["SSTP", "Kriging", "ProtocolResult", "log_normalised_ei", "maximise_ei",
           "run_protocol", "sample"]
