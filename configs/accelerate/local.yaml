# One process on this machine (CPU, or one GPU if there is one): what `accelerate launch` would guess, written
# down so that it does not print its "values were not passed" notice. No file in your home is read or written.
#   accelerate launch --config_file configs/accelerate/local.yaml scripts/finetune.py --head lie
# Two CPU processes: configs/accelerate/cpu_2proc.yaml; several GPUs: ddp.yaml, fsdp.yaml, deepspeed_zero2.yaml.
compute_environment: LOCAL_MACHINE
distributed_type: "NO"
num_machines: 1
machine_rank: 0
num_processes: 1
mixed_precision: "no"
main_training_function: main
use_cpu: false
