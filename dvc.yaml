# Code deps list the modules a stage's results depend on; pure plumbing (config parsing, CLI,
# atomic writes) is left out so that adding a later stage's params does not retrain the agent.
stages:
  train_source:
    cmd: >-
      python stages/train_source.py
      --model models/q_source.pt
      --metrics metrics/source.json
      --curve metrics/plots/source_curve.csv
    deps:
      - stages/train_source.py
      - src/ktrl/source.py
      - src/ktrl/pqn.py
      - src/ktrl/dqn.py
      - src/ktrl/replay.py
      - src/ktrl/losses.py
      - src/ktrl/networks.py
      - src/ktrl/envs.py
      - src/ktrl/play.py
      - src/ktrl/progress.py
    params:
      - seed
      - device
      - env
      - source
    outs:
      - models/q_source.pt
    metrics:
      - metrics/source.json:
          cache: false
    plots:
      - metrics/plots/source_curve.csv:
          cache: false
          x: step
          y: reward
          title: "train_source: mean score of the last 20 training games"

  collect_source_memory:
    cmd: >-
      python stages/collect_memory.py --role source
      --model models/q_source.pt
      --out data/memories/source.zarr
      --metrics metrics/source_memory.json
    deps:
      - stages/collect_memory.py
      - src/ktrl/collect.py
      - src/ktrl/memory.py
      - src/ktrl/envs.py
      - src/ktrl/play.py
      - models/q_source.pt
    params:
      - seed
      - device
      - env
      - memory
    outs:
      - data/memories/source.zarr
    metrics:
      - metrics/source_memory.json:
          cache: false

  collect_target_memory:
    cmd: >-
      python stages/collect_memory.py --role target
      --out data/memories/target.zarr
      --metrics metrics/target_memory.json
    deps:
      - stages/collect_memory.py
      - src/ktrl/collect.py
      - src/ktrl/memory.py
      - src/ktrl/envs.py
      - src/ktrl/play.py
    params:
      - seed
      - env
      - memory.transitions
      - memory.num_envs
      - memory.chunk_transitions
      - target
    outs:
      - data/memories/target.zarr
    metrics:
      - metrics/target_memory.json:
          cache: false
