"""tuning: gradient-based tuning and vectorised sweeps built on ladrc_jax.

This package imports ``ladrc_jax``; ``ladrc_jax`` never imports it.
"""

from tuning.baselines import SearchResult, grid_search, random_search
from tuning.checkpoint import load_checkpoint, save_checkpoint
from tuning.constraints import ConstraintError, Constraints, MarginLimit, margin_limit, restore
from tuning.fit import (
                        History,
                        choose_mode,
                        default_optimizer,
                        fit,
                        gradient_cost,
                        measure_costs,
                        rollouts_to_reach,
)
from tuning.front import Front, front_figure, robustness_front
from tuning.objective import (
                        DEFAULT_SCENARIOS,
                        TUNING_PLAN,
                        CustomObjective,
                        Objective,
                        ObjectiveConfig,
                        Terms,
                        Weights,
                        build_scenarios,
                        heldout_scenarios,
                        make_heldout,
                        make_objective,
)
from tuning.parameterization import (
                        DEFAULT_BOUNDS,
                        Parameterization,
                        StabilityLimit,
                        check_start,
                        default_limit,
                        parameterization,
                        project_stable,
                        stability_limit,
)
from tuning.pareto import ParetoFront, effort_scales, pareto_front
