# Code deps list every module a stage executes (tests/test_pipeline*.py trace the stages and fail
# on one missing); pure plumbing (tests/deps_trace.py: PLUMBING) is left out, so that adding a later
# stage's params does not retrain the agent. Every output but the report's is cached, so that the
# run-cache can restore a stage (dvc push --run-cache; the bundled remote, docs/reproduce.md); the
# report's pages and figures stay in git, where the README shows them.
plots:
  # One declaration per view; the plot files themselves are cached stage outputs.
  - source_curve:
      x: step
      y:
        metrics/plots/source_curve.csv: reward
      title: "train_source: mean score of the last 20 training games"
  - correspondence_eval:
      x: step
      y:
        metrics/plots/correspondence_eval.csv: eval_reward
      title: "learn_correspondence: mean score of Q_S(G_T(s)) on the target task"
  # The loss terms differ by four orders of magnitude (GAN about 1, L_M about 1e-4): one view each.
  - correspondence_adversarial:
      x: step
      y:
        metrics/plots/correspondence_losses.csv: [gan, d]
      title: "learn_correspondence: GAN term of the generators and discriminator loss"
  - correspondence_cycle:
      x: step
      y:
        metrics/plots/correspondence_losses.csv: cyc
      title: "learn_correspondence: L_cyc (unweighted)"
  - correspondence_q:
      x: step
      y:
        metrics/plots/correspondence_losses.csv: q
      title: "learn_correspondence: L_Q (unweighted)"
  - correspondence_model:
      x: step
      y:
        metrics/plots/correspondence_losses.csv: m
      title: "learn_correspondence: L_M (unweighted)"
  - correspondence_features:
      x: step
      y:
        metrics/plots/correspondence_losses.csv: f
      title: "learn_correspondence: L_F, Q_S's features (unweighted; 0 unless feature_weight > 0)"
  - finetune:
      x: step
      y:
        metrics/plots/finetune_transfer.csv: reward
        metrics/plots/finetune_naive.csv: reward
        metrics/plots/finetune_scratch.csv: reward
      title: "Target task: mean score of the last 20 games against agent steps"
  - metrics/figures/env_model_strip.png
  - metrics/figures/correspondence_strips

stages:
  train_source:
    cmd: >-
      python stages/train_source.py
      --model models/q_source.pt
      --metrics metrics/source.json
      --curve metrics/plots/source_curve.csv
    deps:
      - stages/train_source.py
      - src/ktrl/checkpoint.py
      - src/ktrl/dqn.py
      - src/ktrl/envs.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/losses.py
      - src/ktrl/modelio.py
      - src/ktrl/play.py
      - src/ktrl/pqn.py
      - src/ktrl/progress.py
      - src/ktrl/replay.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/source.py
      - src/ktrl/training.py
      - src/ktrl/unit_range.py
    params:
      - seed
      - device
      - env
      - source
    outs:
      - models/q_source.pt
      - metrics/plots/source_curve.csv
    metrics:
      - metrics/source.json

  collect_source_memory:
    cmd: >-
      python stages/collect_memory.py --role source
      --model models/q_source.pt
      --out data/memories/source.zarr
      --metrics metrics/source_memory.json
    deps:
      - stages/collect_memory.py
      - src/ktrl/collect.py
      - src/ktrl/envs.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/memory.py
      - src/ktrl/modelio.py
      - src/ktrl/play.py
      - src/ktrl/progress.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/unit_range.py
      - models/q_source.pt
    params:
      - seed
      - device
      - env
      - memory
    outs:
      - data/memories/source.zarr
    metrics:
      - metrics/source_memory.json

  collect_target_memory:
    cmd: >-
      python stages/collect_memory.py --role target
      --out data/memories/target.zarr
      --metrics metrics/target_memory.json
    deps:
      - stages/collect_memory.py
      - src/ktrl/collect.py
      - src/ktrl/envs.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/frames/variants.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/memory.py
      - src/ktrl/play.py
      - src/ktrl/progress.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - targets/example.py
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
      - metrics/target_memory.json

  train_env_model:
    cmd: >-
      python stages/train_env_model.py
      --memory data/memories/source.zarr
      --model models/env_model.pt
      --metrics metrics/env_model.json
      --strip metrics/figures/env_model_strip.png
    deps:
      - stages/train_env_model.py
      - src/ktrl/checkpoint.py
      - src/ktrl/env_model_fit.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/env_model.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/generators.py
      - src/ktrl/formats/frames/structured.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/env_model.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/images.py
      - src/ktrl/imports.py
      - src/ktrl/memory.py
      - src/ktrl/modelio.py
      - src/ktrl/progress.py
      - src/ktrl/runtime.py
      - src/ktrl/unit_range.py
      - data/memories/source.zarr
    params:
      - seed
      - device
      - env.game
      - env_model
    outs:
      - models/env_model.pt
      - metrics/figures/env_model_strip.png
    metrics:
      - metrics/env_model.json

  learn_correspondence:
    cmd: >-
      python stages/learn_correspondence.py
      --q-source models/q_source.pt
      --env-model models/env_model.pt
      --source-memory data/memories/source.zarr
      --target-memory data/memories/target.zarr
      --model models/g_target.pt
      --metrics metrics/correspondence.json
      --eval-curve metrics/plots/correspondence_eval.csv
      --loss-curve metrics/plots/correspondence_losses.csv
      --strips metrics/figures/correspondence_strips
    deps:
      - stages/learn_correspondence.py
      - src/ktrl/checkpoint.py
      - src/ktrl/correspondence.py
      - src/ktrl/cyclegan.py
      - src/ktrl/env_model_fit.py
      - src/ktrl/envs.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/env_model.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/figures.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/frame_cache.py
      - src/ktrl/formats/frames/generators.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/structured.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/frames/variants.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/env_model.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/figures.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/gan_losses.py
      - src/ktrl/image_pool.py
      - src/ktrl/images.py
      - src/ktrl/imports.py
      - src/ktrl/memory.py
      - src/ktrl/modelio.py
      - src/ktrl/play.py
      - src/ktrl/progress.py
      - src/ktrl/q_views.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/start_search.py
      - src/ktrl/training.py
      - src/ktrl/unit_range.py
      - src/ktrl/weight_average.py
      - models/q_source.pt
      - models/env_model.pt
      - data/memories/source.zarr
      - data/memories/target.zarr
      - targets/example.py
    params:
      - seed
      - device
      - lambda_cyc
      - lambda_q
      - lambda_m
      - env
      - target
      - correspondence
    outs:
      - models/g_target.pt
      - metrics/plots/correspondence_eval.csv
      - metrics/plots/correspondence_losses.csv
      - metrics/figures/correspondence_strips
    metrics:
      - metrics/correspondence.json

  evaluate:
    cmd: >-
      python stages/evaluate.py
      --q-source models/q_source.pt
      --g-target models/g_target.pt
      --metrics metrics/evaluate.json
    deps:
      - stages/evaluate.py
      - src/ktrl/checkpoint.py
      - src/ktrl/correspondence.py
      - src/ktrl/envs.py
      - src/ktrl/evaluation.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/figures.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/frame_cache.py
      - src/ktrl/formats/frames/generators.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/structured.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/frames/variants.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/modelio.py
      - src/ktrl/play.py
      - src/ktrl/progress.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/still_gate.py
      - src/ktrl/unit_range.py
      - src/ktrl/weight_average.py
      - models/q_source.pt
      - models/g_target.pt
      - targets/example.py
    params:
      - seed
      - device
      - env
      - target
      - evaluate
    metrics:
      - metrics/evaluate.json

  finetune_transfer:
    cmd: >-
      python stages/finetune.py --arm transfer
      --q-source models/q_source.pt --g-target models/g_target.pt
      --model models/q_finetune_transfer.pt
      --metrics metrics/finetune_transfer.json
      --curve metrics/plots/finetune_transfer.csv
    deps:
      - stages/finetune.py
      - src/ktrl/checkpoint.py
      - src/ktrl/dqn.py
      - src/ktrl/envs.py
      - src/ktrl/finetune.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/frame_cache.py
      - src/ktrl/formats/frames/generators.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/structured.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/frames/variants.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/losses.py
      - src/ktrl/modelio.py
      - src/ktrl/pqn.py
      - src/ktrl/progress.py
      - src/ktrl/replay.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/training.py
      - src/ktrl/unit_range.py
      - models/q_source.pt
      - models/g_target.pt
      - targets/example.py
    params:
      - seed
      - device
      - env
      - source
      - target
      - finetune.total_steps
      - finetune.curve_every
      - finetune.checkpoint_seconds
      - finetune.threshold
      - finetune.stop_after_games
      - finetune.eps_start
      - finetune.lr_scale
    outs:
      - models/q_finetune_transfer.pt
      - metrics/plots/finetune_transfer.csv
    metrics:
      - metrics/finetune_transfer.json

  finetune_naive:
    cmd: >-
      python stages/finetune.py --arm naive
      --q-source models/q_source.pt
      --model models/q_finetune_naive.pt
      --metrics metrics/finetune_naive.json
      --curve metrics/plots/finetune_naive.csv
    deps:
      - stages/finetune.py
      - src/ktrl/checkpoint.py
      - src/ktrl/dqn.py
      - src/ktrl/envs.py
      - src/ktrl/finetune.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/losses.py
      - src/ktrl/modelio.py
      - src/ktrl/pqn.py
      - src/ktrl/progress.py
      - src/ktrl/replay.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/training.py
      - src/ktrl/unit_range.py
      - models/q_source.pt
    params:
      - seed
      - device
      - env
      - source
      - target
      - finetune.total_steps
      - finetune.curve_every
      - finetune.checkpoint_seconds
      - finetune.threshold
      - finetune.stop_after_games
      - finetune.eps_start
      - finetune.lr_scale
    outs:
      - models/q_finetune_naive.pt
      - metrics/plots/finetune_naive.csv
    metrics:
      - metrics/finetune_naive.json

  finetune_scratch:
    cmd: >-
      python stages/finetune.py --arm scratch
      --model models/q_finetune_scratch.pt
      --metrics metrics/finetune_scratch.json
      --curve metrics/plots/finetune_scratch.csv
    deps:
      - stages/finetune.py
      - src/ktrl/checkpoint.py
      - src/ktrl/dqn.py
      - src/ktrl/envs.py
      - src/ktrl/finetune.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/envs.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/formats/vectors/networks.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - src/ktrl/losses.py
      - src/ktrl/modelio.py
      - src/ktrl/pqn.py
      - src/ktrl/progress.py
      - src/ktrl/replay.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/training.py
      - src/ktrl/unit_range.py
    params:
      - seed
      - device
      - env
      - source
      - target
      - finetune.total_steps
      - finetune.curve_every
      - finetune.checkpoint_seconds
      - finetune.threshold
      - finetune.stop_after_games
    outs:
      - models/q_finetune_scratch.pt
      - metrics/plots/finetune_scratch.csv
    metrics:
      - metrics/finetune_scratch.json

  compare_finetune:
    cmd: >-
      python stages/compare_finetune.py
      --transfer metrics/plots/finetune_transfer.csv
      --naive metrics/plots/finetune_naive.csv
      --scratch metrics/plots/finetune_scratch.csv
      --metrics metrics/finetune.json
    deps:
      - stages/compare_finetune.py
      - src/ktrl/finetune.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/games.py
      - src/ktrl/imports.py
      - metrics/plots/finetune_transfer.csv
      - metrics/plots/finetune_naive.csv
      - metrics/plots/finetune_scratch.csv
    params:
      - finetune.threshold
      - finetune.total_steps
    metrics:
      - metrics/finetune.json

  report:
    cmd: >-
      python stages/report.py
      --q-source models/q_source.pt
      --g-target models/g_target.pt
    deps:
      - stages/report.py
      - src/ktrl/envs.py
      - src/ktrl/formats/base.py
      - src/ktrl/formats/frames/envs.py
      - src/ktrl/formats/frames/figures.py
      - src/ktrl/formats/frames/format.py
      - src/ktrl/formats/frames/frame_cache.py
      - src/ktrl/formats/frames/generators.py
      - src/ktrl/formats/frames/networks.py
      - src/ktrl/formats/frames/structured.py
      - src/ktrl/formats/frames/transforms.py
      - src/ktrl/formats/frames/variants.py
      - src/ktrl/formats/registry.py
      - src/ktrl/formats/vectors/format.py
      - src/ktrl/games.py
      - src/ktrl/images.py
      - src/ktrl/imports.py
      - src/ktrl/modelio.py
      - src/ktrl/movie.py
      - src/ktrl/report.py
      - src/ktrl/report_collect.py
      - src/ktrl/report_figures.py
      - src/ktrl/report_tables.py
      - src/ktrl/runtime.py
      - src/ktrl/seeds.py
      - src/ktrl/still_gate.py
      - src/ktrl/tables.py
      - src/ktrl/unit_range.py
      - models/q_source.pt
      - models/g_target.pt
      - metrics/correspondence.json
      - metrics/evaluate.json
      - metrics/finetune.json
      - metrics/plots/source_curve.csv
      - metrics/plots/correspondence_eval.csv
      - metrics/plots/finetune_transfer.csv
      - metrics/plots/finetune_naive.csv
      - metrics/plots/finetune_scratch.csv
      - targets/example.py
    params:
      - seed
      - env
      - target
      - evaluate.epsilon
      - evaluate.still_gate
      - lambda_cyc
      - lambda_q
      - lambda_m
      - correspondence.generator
      - correspondence.steps
      - report
    outs:
      - metrics/figures/report:
          cache: false
      - metrics/results.md:
          cache: false
      - metrics/ablation.md:
          cache: false
