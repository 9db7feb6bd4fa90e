"""Search: the undetected-target map (``docs/search.md``)."""

from jaxmtt.search.map import (
    PlanWindow,
    SearchGrid,
    cell_centres,
    cell_of,
    fuse_maps,
    look_cells,
    look_map,
    open_fraction,
    plan_window,
    predict_map,
    prior_per_cell,
    return_lost,
    search_cost_weight,
    search_grid,
    view_fraction,
    window_size,
)

__all__ = [
    "PlanWindow",
    "SearchGrid",
    "cell_centres",
    "cell_of",
    "fuse_maps",
    "look_cells",
    "look_map",
    "open_fraction",
    "plan_window",
    "predict_map",
    "prior_per_cell",
    "return_lost",
    "search_cost_weight",
    "search_grid",
    "view_fraction",
    "window_size",
]
