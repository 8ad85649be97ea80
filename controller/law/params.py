"""The law code and parameter vector of an MRD strategy, from the configuration: the one definition the
service (`service.strategy`) and the offline study share.

    BLF-MRD     the BLF law on the relative-degree-two model, [blf] gains (docs/method.md §5)
    SMC-MRD     the SMC law on the same model, [smc] gains (docs/method.md §7.2)
    BLF-MRD-FT  BLF-MRD in the feedthrough formulation: the output assigned through the direct
                feedthrough of the damper forces, no gains (docs/control-model.md)

Not RT-safe (built once at start-up; the vector is a constant of the configured service).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.law.pipeline import LAW_BLF, LAW_FT, LAW_SMC, controller_params

MRD_STRATEGIES = ("BLF-MRD-FT", "BLF-MRD", "SMC-MRD")
GAIN_SETS = ("paper",)
#: "paper": the laws on the relative-degree-two model as published; "feedthrough": the BLF output
#: assigned through the direct feedthrough of the damper forces (docs/control-model.md)
FORMULATIONS = ("paper", "feedthrough")

# strategy name -> (law of the paper formulation, the formulation it denotes by default)
_STRATEGIES = {"BLF-MRD": (LAW_BLF, "paper"), "SMC-MRD": (LAW_SMC, "paper"), "BLF-MRD-FT": (LAW_BLF, "feedthrough")}


@dataclass(frozen=True)
class LawParams:
    """What the compiled pipeline needs of a strategy: `vector` (layout `pipeline.C_*`, the law code in
    `vector[C_LAW]`) and, for the study's records, how it was made."""

    strategy: str
    law: int
    formulation: str
    gain_set: str
    vector: np.ndarray


def gains_from_config(cfg, gain_set: str = "paper") -> dict:
    """The paper's gains ([blf] and [smc] of the configuration) as one mapping. Not RT-safe."""
    if gain_set == "paper":
        return {**cfg["blf"], **cfg["smc"]}
    raise ValueError(f"gain set {gain_set!r}: allowed {', '.join(GAIN_SETS)}")


def law_params(strategy: str, cfg, gain_set: str = "paper", formulation: str | None = None) -> LawParams:
    """The parameters of MRD strategy `strategy` (one of MRD_STRATEGIES) under `cfg`; `formulation`
    None means the strategy's own ("feedthrough" for BLF-MRD-FT, "paper" otherwise). Not RT-safe."""
    if strategy not in _STRATEGIES:
        raise ValueError(f"strategy {strategy!r}: the control law is defined for {', '.join(MRD_STRATEGIES)}")
    law, own = _STRATEGIES[strategy]
    formulation = own if formulation is None else formulation
    if formulation not in FORMULATIONS:
        raise ValueError(f"formulation {formulation!r}: allowed {', '.join(FORMULATIONS)}")
    if own == "feedthrough" and formulation != own:
        raise ValueError(f"formulation {formulation!r}: {strategy} is the feedthrough formulation of BLF-MRD")
    gains = gains_from_config(cfg, gain_set)
    if formulation == "feedthrough":
        if law != LAW_BLF:
            raise ValueError(f"formulation 'feedthrough' is defined for BLF-MRD only (for {strategy} both laws "
                             f"reduce to the same inversion; see docs/control-model.md)")
        law = LAW_FT
        gain_set = "none"  # the feedthrough formulation uses no gains (docs/control-model.md)
    return LawParams(strategy, law, formulation, gain_set, controller_params(cfg, law, gains))
