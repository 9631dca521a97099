"""The end-of-sweep table: mean ± sample std over the finished trials' seeds, per method x family."""
import pandas as pd

from sami_ray.runtime.index import summary_table


def test_the_summary_table_gives_mean_and_sample_std_of_finished_trials():
    frame = pd.DataFrame({
        "method": ["tesac", "tesac", "tesac", "satesac"], "family": ["Hopper"] * 4,
        "status": ["TERMINATED", "TERMINATED", "ERROR", "TERMINATED"],
        "eval_train": [100.0, 200.0, 9999.0, 50.0]})
    rows = {line.split()[0]: line for line in summary_table(frame).splitlines()[1:]}
    assert "150.0 ±   70.7" in rows["tesac"] and "2/3" in rows["tesac"]  # sample std of 100, 200; the error left out
    assert "50.0 ±      -" in rows["satesac"]  # one seed: no std
