# The CPU experiment: `python scripts/run_experiment.py` runs the geometry study configured in configs/study.yaml
# (issue 20: fair by construction): tasks with a known true chunk distribution (delta, keypose, chunk), every head x 5
# training seeds, scored against the truth with each geometry's floor; results in results/study_fair/, docs/results.md.
# Study fields can be overridden here or on the command line: `--set study.seeds=[0,1,2]`.
name: cpu_study
mode: study
study_config: configs/study.yaml
