# The geometry study with the second instrument (issue 20): configs/study_adaln.yaml (adaLN conditioning, the executed
# embedding); results in results/study_adaln/ and docs/results_adaln.md. `--set study.tasks=[delta]` runs the negative
# control alone (what this configuration was run with first).
name: cpu_study_adaln
mode: study
study_config: configs/study_adaln.yaml
