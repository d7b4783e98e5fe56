"""The whole camshaft (issue 16 §1): every lobe's valvetrain on one torsional chain of the shaft, coupled
both ways (the cam angle each lobe sees is the drive angle minus the shaft twist at the lobe; the lobe
torques twist the shaft). numpy/scipy/numba only, no ROS. See docs/camshaft.md.

    from valvetrain_twin.camshaft import load_camshaft, simulate_camshaft
"""

from __future__ import annotations

from .chain import TorsionChain, build_chain
from .coupled import CamBlock, Camshaft, CamshaftResult, Lobe, simulate_camshaft
from .layout import DEFAULT_CAMSHAFT_CONFIG, build_camshaft, firing_offsets_crank_deg, load_camshaft_config

__all__ = ["DEFAULT_CAMSHAFT_CONFIG", "CamBlock", "Camshaft", "CamshaftResult", "Lobe", "TorsionChain", "build_camshaft",
           "build_chain", "firing_offsets_crank_deg", "load_camshaft_config", "simulate_camshaft"]
