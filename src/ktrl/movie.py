"""A short GIF of the transferred agent at play: each target frame it saw beside G_T of it, the
policy argmax_a Q_S(G_T(s), a) on the target task, with the score so far.

    python -m ktrl.movie                 metrics/figures/report/transfer.gif from params.yaml,
                                         models/q_source.pt and models/g_target.pt
    python -m ktrl.movie --preset NAME --q-source Q --g-target G --out X.gif
                                         the same for a named experiment's models, its target
                                         task from params.yaml with preset NAME applied, G_T
                                         behind the still gate where it sets evaluate.still_gate

The report writes the same file; this command is for a G_T of one's own (--g-target).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from torch import nn

from ktrl.cli import run_stage, stage_parser
from ktrl.config import Params
from ktrl.envs import EpisodeTracker
from ktrl.errors import KtError
from ktrl.formats.registry import load_generator, load_qnetwork, state_format
from ktrl.images import frames_grid, labelled
from ktrl.io import atomic_path
from ktrl.params import load_params
from ktrl.presets import PRESETS, preset_params
from ktrl.seeds import ILLUSTRATION
from ktrl.still_gate import still_gated

MOVIE = Path("metrics/figures/report/transfer.gif")


def record_transfer(params: Params, q_net: nn.Module, g_t: nn.Module, device: torch.device, steps: int,
                    seed: int) -> tuple[list[np.ndarray], list[str]]:
    """Play one game of the target task (at most `steps` agent steps) with evaluate's epsilon.
    Returns one picture per step, the newest target frame (left) beside G_T of it (right), and
    the score after that step (the agent's points against the opponent's, once it has any)."""
    fmt = state_format(params.env)
    if not fmt.pictured:
        raise KtError(f"env.game {params.env.game!r}: the movie shows pictures of states; "
                      f"{fmt.kind_words} have none")
    q_net.eval()
    g_t.eval()
    rng = np.random.default_rng(seed)
    mapped_stream = fmt.stream_map(g_t, device)
    pictures, scores = [], []
    points = [0, 0]  # the agent's, the opponent's
    with fmt.open_envs(params.env, 1, seed, params.target) as envs:
        obs = envs.reset()
        tracker = EpisodeTracker(1)
        for _ in range(steps):
            with torch.no_grad():
                mapped = mapped_stream(obs)
                action = q_net(mapped).argmax(1).cpu().numpy()
            if rng.random() < params.evaluate.epsilon:
                action = rng.integers(0, envs.n_actions, 1)
            seen, made = fmt.state_picture(obs[0]), fmt.state_picture(mapped[0])
            step = envs.step(action.astype(np.int64))
            reward = float(step.reward[0])
            points[0] += reward > 0
            points[1] += reward < 0
            pictures.append(frames_grid([np.stack([seen, made])]))
            scores.append(f"agent {points[0]} : {points[1]} opponent" if points[1] else f"score {points[0]}")
            if tracker.update(step.reward, step.terminated | step.truncated):
                break
            obs = step.obs
    return pictures, scores


def save_gif(path: str | Path, pictures: list[np.ndarray], captions: list[str], title: str,
             scale: int = 2, every: int = 2, frame_ms: int = 133) -> Path:
    """Every `every`-th picture, upscaled and captioned, as a looping GIF (atomically)."""
    images = [labelled(p, scale, f"{title}  |  {c}").convert("L")
              for p, c in zip(pictures[::every], captions[::every], strict=True)]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], duration=frame_ms, loop=0)
    return Path(path)


def write_movie(params: Params, q_source: str | Path, g_target: str | Path, path: str | Path = MOVIE,
                steps: int = 600, device: str = "cpu", still_gate: bool = False) -> Path:
    """The GIF of Q_S∘G_T playing params' target task; with `still_gate`, G_T behind the gate of
    ktrl.still_gate."""
    dev = torch.device(device)
    q_net, _ = load_qnetwork(q_source, dev)
    g_t = load_generator(g_target, dev)
    if still_gate:
        g_t = still_gated(g_t, state_format(params.env))
    pictures, scores = record_transfer(params, q_net, g_t, dev, steps, ILLUSTRATION.seed(params.seed))
    gate = ", behind the still gate" if still_gate else ""
    title = f"{params.target.transform} {params.env.game}: target s | G_T(s){gate}"
    return save_gif(path, pictures, scores, title)


def main(argv: list[str] | None = None) -> None:
    def run(args_: list[str] | None) -> None:
        parser = stage_parser(__doc__)
        parser.add_argument("--preset", choices=sorted(PRESETS), help="params.yaml with this preset applied")
        parser.add_argument("--q-source", default="models/q_source.pt")
        parser.add_argument("--g-target", default="models/g_target.pt")
        parser.add_argument("--out", default=str(MOVIE))
        parser.add_argument("--steps", type=int, default=600, help="agent steps at most (one game)")
        args = parser.parse_args(args_)
        params = preset_params(args.preset, args.params) if args.preset else load_params(args.params)
        print(write_movie(params, args.q_source, args.g_target, args.out, args.steps,
                          still_gate=params.evaluate.still_gate))

    run_stage(run, argv, log_dir=None)


if __name__ == "__main__":
    main()
