"""jaxstl: Signal Temporal Logic robustness as fast, jit-able JAX functions.

The public API (pinned by docs/semantics.md §6):

    phi = jaxstl.parse("eventually[0,15](v > 0.5) and always[0,20](z > 0.7)")
    sem = jaxstl.semantics("sss")                    # classical, agm, lse, softmax, sss
    rho = jaxstl.robustness(phi, {"v": v, "z": z}, sem)   # offline, [..., T] -> [..., T]
    mon = jaxstl.Monitor(phi, sem)                   # online: the reward
    host = jaxstl.HostMonitor(phi, sem)              # online, one stream in Python floats
"""

from jaxstl.offline import robustness
from jaxstl.host import HostMonitor
from jaxstl.online import Monitor, MonitorState
from jaxstl.parser import ParseError, parse
from jaxstl.semantics import (ALL_SEMANTICS, EXTENSIONS, SEMANTICS, VARIANTS, Semantics,
                              semantics)
from jaxstl.syntax import F, Formula, break_weighted, tightened, to_past

__all__ = ["parse", "ParseError", "F", "Formula", "to_past", "tightened",
           "break_weighted", "semantics", "Semantics",
           "SEMANTICS", "VARIANTS", "EXTENSIONS", "ALL_SEMANTICS", "robustness", "Monitor",
           "MonitorState", "HostMonitor"]
__version__ = "0.1.0"
