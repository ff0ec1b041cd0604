"""Commands of the torch backend: `neuroblimp train` and `neuroblimp ir from-torch`.

Nothing here imports torch at module level, so `neuroblimp --help` stays fast.
"""

from __future__ import annotations

import argparse
from typing import Any

from nbcore.outputs import add_force

#: What `train` writes into RUN_DIR (FORMATS.md); `--force` replaces these and nothing else.
RUN_ENTRIES = ("best.json", "logbook.csv", "loss.png", "run.json")


def register(sub: argparse._SubParsersAction) -> None:
    """`neuroblimp train`: surrogate-gradient BPTT through the closed loop."""
    p = sub.add_parser(
        "train", help="train an SNN or ANN controller by BPTT through the closed loop (torch)",
        description="Surrogate-gradient training (PyTorch): backpropagation through time "
        "through the controller and the plant over batches of the paper's training episodes, "
        "with a fast-sigmoid or straight-through spike surrogate and a straight-through "
        "position-encoder surrogate; genes are clamped to the search domains after each "
        "step. From random genomes (several restarts side by side) or fine-tuning --init "
        "NET.json. Scored like evolution (same final episodes and waypoints for the same "
        "seed). Writes RUN_DIR: best.json, logbook.csv, loss.png, run.json (FORMATS.md).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--controller", choices=("snn", "ann", "pid"), default=None,
                   help="what to train (default: the kind of --init, else snn)")
    p.add_argument("--init", metavar="NET.json", help="fine-tune this network (e.g. an "
                   "evolved best.json) instead of starting from random genomes")
    p.add_argument("--epochs", type=int, default=200, help="optimizer steps")
    p.add_argument("--lr", type=float, default=None, help="Adam step size, as a fraction of "
                   "each gene's search-domain width (default 0.02; 0.002 with --init)")
    p.add_argument("--seed", type=int, default=0, help="run seed (episodes, initial genomes)")
    p.add_argument("--plant", metavar="PLANT.json", help="plant model (default: "
                   "blimp.model's)")
    p.add_argument("--episodes", type=int, default=8, help="training episodes per epoch")
    p.add_argument("--restarts", type=int, default=None, help="independent initialisations "
                   "trained side by side (default 8; 1 with --init)")
    p.add_argument("--noise", type=float, default=0.1, help="radar noise std [m]")
    p.add_argument("--final-episodes", type=int, default=5, help="evaluation episodes")
    p.add_argument("--surrogate", choices=("fast-sigmoid", "straight-through"),
                   default="fast-sigmoid", help="spike surrogate gradient")
    p.add_argument("--slope", type=float, default=5.0, help="fast-sigmoid slope [1/V]")
    p.add_argument("--encoder-width", type=float, default=0.05, help="width of the soft "
                   "bin edges of the encoder surrogate [m]")
    p.add_argument("--truncate", type=int, default=50, help="truncated BPTT window in "
                   "control steps (0: through the whole episode)")
    p.add_argument("--grad-clip", type=float, default=1.0, help="gradient norm limit per "
                   "restart (domain units)")
    p.add_argument("--hidden", default=None, help="sizes: SNN hidden neurons (5) or ANN "
                   "hidden widths as 3,2")
    p.add_argument("--eval-every", type=int, default=1, help="epochs between evaluations")
    p.add_argument("--device", default=None, help="torch device (default: cuda if present, "
                   "else cpu)")
    p.add_argument("--dtype", choices=("float64", "float32"), default="float64")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: "
                   "torch's; 1 is fastest on a loaded machine)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.add_argument("-o", "--out", metavar="RUN_DIR", required=True, help="run folder")
    add_force(p, "results in RUN_DIR")
    p.set_defaults(func=cmd_train)


def register_ir(irs: argparse._SubParsersAction) -> None:
    """`neuroblimp ir from-torch`: the authors' saved ANN state dicts."""
    p = irs.add_parser(
        "from-torch", help="import a saved PyTorch ANN (state dict) into the ANN IR",
        description="Import the authors' 1-3-2-1 ANN from a PyTorch state dict (keys "
        "layer.0, layer.1, layer.2 .weight/.bias), read with torch.load(weights_only=True). "
        "A pickled module is refused: save its weights with "
        "torch.save(model.state_dict(), path).")
    p.add_argument("file", metavar="FILE.pth")
    p.add_argument("-o", "--output", required=True, metavar="NET.json", help="'-': stdout")
    add_force(p, "output")
    p.add_argument("--u-max", type=float, default=3.3, help="output clamp [V]")
    p.add_argument("--dt", type=float, default=0.2, help="control period [s]")
    p.add_argument("--scale", type=float, default=1.0, help="multiply the output layer "
                   "(e.g. 0.33 for a network that outputs motor speed units 0..10)")
    p.add_argument("--json", action="store_true", help="print a JSON summary")
    p.set_defaults(func=cmd_from_torch)


def _hidden(text: str | None, kind: str) -> Any:
    from nbcore.errors import UserError

    if text is None:
        return None
    try:
        sizes = tuple(int(s) for s in str(text).split(",") if s.strip())
    except ValueError:
        raise UserError(f"--hidden must be integers separated by commas, got {text!r}") \
            from None
    if not sizes or min(sizes) < 1:
        raise UserError(f"--hidden must be positive sizes, got {text!r}")
    if kind == "snn":
        if len(sizes) != 1:
            raise UserError("--hidden for an SNN is one number (hidden neurons)")
        return sizes[0]
    return sizes


def cmd_train(args: argparse.Namespace) -> int:
    import sys

    from nbcore.errors import UserError, require
    from nbcore.outputs import claim_run_folder

    claim_run_folder(args.out, force=args.force, entries=RUN_ENTRIES,
                     inputs=[args.init, args.plant])
    torch = require("torch", "torch")
    if args.device is not None:
        check_device(torch, args.device)
    from backends.torch.train import TrainConfig, train, write_run

    if args.threads is not None:
        if args.threads < 1:
            raise UserError(f"--threads must be >= 1, got {args.threads}")
        torch.set_num_threads(args.threads)

    controller = args.controller
    if controller is None and args.init:
        import snnir

        controller = snnir.load(args.init).kind
    controller = controller or "snn"
    restarts = args.restarts if args.restarts is not None else (1 if args.init else 8)
    lr = args.lr if args.lr is not None else (0.002 if args.init else 0.02)
    cfg = TrainConfig(controller=controller, epochs=args.epochs, lr=lr, seed=args.seed,
                      episodes=args.episodes, restarts=restarts, noise=args.noise,
                      final_episodes=args.final_episodes, surrogate=args.surrogate,
                      slope=args.slope, encoder_width=args.encoder_width,
                      grad_clip=args.grad_clip, truncate=args.truncate,
                      hidden=_hidden(args.hidden, controller), init=args.init,
                      eval_every=args.eval_every, device=args.device, dtype=args.dtype,
                      plant=args.plant)
    step = max(1, args.epochs // 20)

    def progress(rec: dict[str, Any]) -> None:
        if args.quiet or (rec["epoch"] % step and rec["epoch"] != args.epochs):
            return
        print(f"epoch {rec['epoch']:>5}  loss {rec['loss_mean']:.4f}  "
              f"fitness {rec['fitness_min']:.4f}  best {rec['best']:.4f}  "
              f"{rec['wall_s']:.1f} s", file=sys.stderr)

    from blimp.model import load_plant

    try:
        res = train(cfg, plant=load_plant(cfg.plant).linear(), on_epoch=progress)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    write_run(res, args.out, cfg)
    summary = {"out": str(args.out), "controller": controller, "fitness": res.fitness,
               "initial_fitness": res.initial_fitness, "waypoint_rmsae": res.waypoint_rmsae,
               "epoch": res.epoch, "restart": res.restart, "wall_s": res.wall_s,
               "device": res.device}
    if args.json:
        from nbcore.console import print_json

        print_json(summary)
    else:
        print(f"wrote {args.out}: best {controller} fitness {res.fitness:.4f} m "
              f"(from {res.initial_fitness:.4f}), waypoints {res.waypoint_rmsae:.4f} m, "
              f"{res.wall_s:.1f} s on {res.device}")
    return 0


def check_device(torch: Any, name: str) -> None:
    """`--device`: a torch device that exists here, or a one-line error."""
    from nbcore.errors import UserError

    try:
        dev = torch.device(name)
    except (RuntimeError, ValueError) as exc:
        raise UserError(f"--device {name}: not a torch device ({exc})") from None
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            raise UserError(f"--device {name}: no CUDA device here (use cpu)")
        if dev.index is not None and not 0 <= dev.index < n:
            raise UserError(f"--device {name}: no such device (this machine has cuda:0.."
                            f"cuda:{n - 1})")
    elif dev.type not in ("cpu", "cuda"):
        raise UserError(f"--device {name}: only cpu and cuda devices are supported")


def cmd_from_torch(args: argparse.Namespace) -> int:
    import snnir
    from backends.torch.state_dict import import_file
    from nbcore.errors import UserError
    from nbcore.outputs import claim, is_stdout

    if is_stdout(args.output) and args.json:
        raise UserError("-o - and --json both write on stdout: choose one")
    claim([args.output], force=args.force, inputs=[args.file], stdout=True)

    net = import_file(args.file, u_max=args.u_max, dt=args.dt, scale=args.scale)
    from nbcore.provenance import provenance

    snnir.save(net, args.output, provenance=provenance(source=str(args.file)))
    sizes = "-".join(str(v) for v in net.sizes.values())
    if args.json:
        from nbcore.console import print_json

        print_json({"file": str(args.file), "output": args.output, "kind": net.kind,
                    "sizes": net.sizes})
    elif not is_stdout(args.output):
        print(f"wrote {args.output} (ann {sizes}, from {args.file})")
    return 0
