# The real experiment. Every key is documented in src/ktrl/config.py, next to its bounds.
seed: 0
device: auto            # auto | cpu | cuda

# Loss weights of the correspondence learner (stage learn_correspondence). Top-level so that
# `dvc exp run -S lambda_q=1` works literally. Experiment 2 of the paper: lambda_m = 10.
lambda_cyc: 0.0
lambda_q: 0.0
lambda_m: 10.0

env:
  game: pong            # any ALE ROM id shipped with ale-py, snake_case
  frame_skip: 4
  noop_max: 30
  repeat_action_probability: 0.0
  num_threads: 2

source:
  algo: pqn             # pqn (fast, default) | dqn (the paper's Algorithm 1)
  total_steps: 2000000
  width: 0.5            # 1.0 is the paper's Nature CNN; half width learns Pong 1.3x faster here
  mlp_hidden: 128       # vector-state tasks only
  layer_norm: true
  conv_norm: map        # map: LayerNorm over a feature map's channels and positions | channels: at each position
  init: torch           # torch: the layers' default first weights | he: He-normal (docs/source-agent.md)
  bf16: false          # true: bf16 autocast, which pays on a GPU or a CPU with amx_bf16 or avx512_bf16
  eval_games: 20
  eval_epsilon: 0.01
  eval_envs: 10
  stop_every: 50000     # stop early once stop_games greedy games average stop_score, evaluated at most
  stop_score: null      #   every N agent steps while the last 20 learning games average stop_gate;
  stop_gate: null       #   0: learn for total_steps (docs/source-agent.md, "Stopping early");
                        #   null: env.game's own (src/ktrl/games.py: pong 18 and 18, breakout none)
  stop_games: 10
  curve_every: 20000
  checkpoint_seconds: 60
  pqn:
    num_envs: 64
    rollout_steps: 16
    epochs: 2
    minibatches: 8
    optimizer: adam       # adam | radam (rectified Adam, as the reference PQN)
    lr: 0.00025
    lr_decay: false
    gamma: 0.99
    td_lambda: 0.65
    eps_start: 1.0
    eps_end: 0.01
    eps_decay_fraction: 0.5   # epsilon at its floor after 1M of the 2M steps (docs/source-agent.md, "Runs")
    max_grad_norm: 10.0
    channels_last: true   # channels-last weights and frames: a faster update on a CPU (docs/source-agent.md)
    overlap: false        # true: choose one half's actions while the other half steps (docs/source-agent.md)
  dqn:
    replay_size: 100000
    batch_size: 32
    learning_starts: 10000
    train_every: 4
    target_sync: 1000
    lr: 0.0001
    gamma: 0.99
    eps_start: 1.0
    eps_end: 0.01
    eps_decay_steps: 250000

memory:
  transitions: 10000
  num_envs: 8
  chunk_transitions: 2500
  source_epsilon: 0.05

target:
  transform: rot90      # frames: identity | rot90 | rot180 | rot270 | hflip | vflip | transpose
                        #   | antitranspose | zoom | shift | invert | gamma | constant_rectangle
                        #   | moving_square | green_lines, or a+b (rot90+invert)
                        # vector states: identity | orthogonal | signed_permutation | affine
                        # either: package.module:function, defined outside ktrl (docs/targets.md)
  map_seed: 0           # draws the map of a vector-state transform
  zoom: 1.2             # transform zoom: the centre 1/1.2 of each side, enlarged back to 84x84
  shift: [6, -4]        # transform shift: 6 pixels right, 4 up
  gamma: 2.0            # transform gamma: grey level 255 (x / 255) ** 2
  env: null             # the target's environment: null for env.game itself; another ALE game with
                        #   the source's actions, or any gymnasium id for vector states (docs/targets.md)

env_model:
  filters: 8
  blocks: 3
  hidden: 128           # vector-state tasks only
  epochs: 10
  batch_size: 32
  lr: 0.001
  val_fraction: 0.1
  change_weight: 5.0
  dead_zone: 0.05       # snap the faint haze of tiny predicted changes to zero
  bf16: false          # true: bf16 autocast, which pays on a GPU or a CPU with amx_bf16 or avx512_bf16

correspondence:
  generator: rotation   # frames: rotation | affine | intensity | affine+intensity | resnet
                        #   | resnet_skip | resnet_rotation | resnet+affine; vector states: linear | mlp
  filters: 16
  blocks: 3
  downsampling: 2       # stride-2 layers of the ResNet generator (CycleGAN's 2)
  framewise: false      # true: one single-frame ResNet maps each frame of the stack alike
  dead_zone: 0.0        # resnet_skip: in use, changes of a frame smaller than this are zero
  coords: false         # resnet, resnet_skip: also feed each pixel's row and column (CoordConv)
  weight_average: 0.0   # > 0: G_T plays and is kept as an average of its weights (EMA, this decay)
  disc_filters: 32
  disc_layers: 3
  hidden: 64            # vector-state tasks only, as disc_hidden
  disc_hidden: 64
  cycle_change_weight: 0.0  # > 0 weights L_cyc's moving pixels (ball, paddles) by 1 + this
  feature_weight: 0.0   # > 0: L1 between Q_S's conv features of s and of G_T(G_S(s))
  identity_weight: 0.0  # > 0: L1 between s and G_T(s) (and t and G_S(t)), CycleGAN's identity term
  cycle_quantize: false # true: the cycle passes through uint8 grey levels (straight-through)
  cycle_noise: 0.0      # std of noise added before that rounding
  steps: 1200
  batch_size: 16
  lr: 0.0002
  rotation_lr: 0.01
  beta1: 0.5
  beta2: 0.999
  decay_fraction: 0.5
  pool_size: 50
  angle_candidates: 120 # a start every 3 degrees, at a random offset: L_M's minimum at the right
                        #   angle is a few degrees wide (python -m ktrl.angle_landscape)
  search_batch: 128
  eval_every: 200
  eval_at_start: false  # true: also evaluate G_T right after the search (update 0); a structured
                        #   generator's search can find the exact map that gradient steps then leave
  eval_games: 5
  eval_starts: false    # true: one game from each start the game can have (Pong: 29), all parallel
  eval_epsilon: 0.0     # > 0: the selection games act at random this often (evaluate.epsilon: as tested)
  eval_envs: 5
  stop_fraction: 0.9    # stop once the selection games average 0.9 of Q_S's score; 0: all the steps
  log_every: 25
  bf16: false          # true: bf16 autocast, which pays on a GPU or a CPU with amx_bf16 or avx512_bf16
  seed_offset: 0       # this stage's seed is seed + seed_offset: -S correspondence.seed_offset=N
                       #   reruns the correspondence alone at another seed (docs/sweeps.md)
  checkpoint_seconds: 60

evaluate:
  games: 30
  epsilon: 0.01         # as the source agent's evaluation
  num_envs: 10
  still_gate: false     # true: G_T's change only where the frame stack is still (ktrl.still_gate)

finetune:
  total_steps: 1200000  # per arm: transfer, naive, scratch
  eps_start: 0.01       # transfer and naive start from a policy; scratch explores from 1.0
  lr_scale: 1.0         # transfer and naive: the source's learning rate times this
  threshold: null       # mean score of the last 20 games that counts as learned; null: env.game's own
                        #   (src/ktrl/games.py: pong -5, 16 points or more against the opponent's 21)
  stop_after_games: 20  # an arm stops once that mean has held the threshold for 20 games in a row;
                        #   0: every arm plays its whole budget (docs/finetuning.md)
  curve_every: 10000
  checkpoint_seconds: 60

report:
  movie_steps: 400      # the GIF of the transferred agent, metrics/figures/report/transfer.gif
