"""Presets of the explorer: the paper's figure families, read from the reproduction's settings.

Each preset is one :class:`~granmix.paper.McCoy_Madras_2005.settings.Family` of
:data:`~granmix.paper.McCoy_Madras_2005.settings.FAMILIES` (Figs. 2-6 and the λ = 2/3
extension). Loading it sets the sliders to the family's shared parameters, the axes and the
θ range to those of its panels in
:data:`~granmix.paper.McCoy_Madras_2005.settings.FIGURES`, and draws its curves as
references. Only those two records of the settings are read; no parameter value is restated
here.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType

from .state import ExploreState


@dataclass(frozen=True)
class Preset:
    """One figure family as explorer views.

    Attributes
    ----------
    key : str
        The family's key in the settings (``fig2``, ``fig3a``, ..., ``lam23_nu1``).
    title : str
        Menu text: figure number and what the family shows.
    changes : dict
        Fields of :class:`~.state.ExploreState` that loading the preset sets.
    curves : tuple of (str, dict)
        Legend label and the :class:`~.state.ExploreState` fields of each curve.
    """

    key: str
    title: str
    changes: dict
    curves: tuple

    def curve_states(self, state: ExploreState) -> list[tuple[str, ExploreState]]:
        """Each curve of the family on the θ grid and axes of ``state``."""
        return [(label, state.with_(**fields)) for label, fields in self.curves]


def _build() -> dict[str, Preset]:
    from ..paper.McCoy_Madras_2005.settings import FAMILIES, FIGURES

    out = {}
    for key, family in FAMILIES.items():
        panels = [(fig, p) for fig in FIGURES.values() for p in fig.panels if p.family == key]
        fig, first = panels[0]
        theta_max = max(p.theta_max for _, p in panels)
        changes = {**family.parameters({}), "xscale": first.xscale, "yscale": first.yscale,
                   "theta_max": theta_max, "preset": key, "method": "auto"}
        fractional = [c["lam"] for c in family.curves if c.get("lam", 0.0) not in (0.0, 1.0)]
        if fractional:  # the λ = 2/3 families open on λ = 2/3, the case the paper could not solve
            changes["lam"] = fractional[0]
        if first.xscale == "log":
            changes["theta_min"] = min(p.theta_min for _, p in panels)
        letters = "".join(p.letter for _, p in panels)
        where = f"Fig. {fig.number}{letters if len(fig.panels) > 1 else ''}"
        curves = tuple((family.label(c, tex=False),
                        {**family.parameters(c), "method": family.method_for(c)})
                       for c in family.curves)
        out[key] = Preset(key, f"{where}: {family.note}", changes, curves)
    return out


#: The presets by family key, in the settings' order.
PRESETS: MappingProxyType = MappingProxyType(_build())
