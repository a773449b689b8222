"""The experiment harness (issue 8): the paper's protocol over many oocytes and controllers.

    design = draw_design(seed, n_oocytes=15, n_trials=10)      # design.py: scenario dicts
    records = run_experiment(design, ("lqr", "pid", "none"))   # runner.py: parallel runs (engines.py)
    result = analyse(records, ("lqr", "pid", "none"))          # stats.py: mean/sd/n, t-test
    print(format_table(result))                                 # table.py: ours beside the paper
    write_plots(records, result, out_dir)                       # plots.py: Fig. 9(a), Fig. 8(f)
"""

from .design import Design, OocyteDraw, Trial, draw_design
from .runner import run_experiment
from .stats import analyse, describe, welch_t_test

__all__ = ["Design", "OocyteDraw", "Trial", "analyse", "describe", "draw_design", "run_experiment",
           "welch_t_test"]
