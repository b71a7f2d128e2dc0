"""``bevloc localize BAG --map MAP --out DIR [--mode classical|learned|combined|dense] [--checkpoint CKPT | --classical] [--preset NAME] [--config FILE]``:
localize a bag in an aerial map."""

from __future__ import annotations

import argparse
import dataclasses

__all__ = ["add_arguments", "run"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="ROS1 .bag file or ROS2 bag folder")
    p.add_argument("--map", required=True, help="aerial map: GeoTIFF, or map_server YAML (with crs/crs_origin)")
    p.add_argument("--out", required=True, help="output folder")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--checkpoint", metavar="CKPT", default=None,
                      help="the model of the learned, dense or combined mode: a safetensors checkpoint (`bevloc export` or "
                           "`bevloc train-dense` output; torch backend) or an ONNX export folder (onnx backend); default: the "
                           "shipped model of the mode (combined: the dense one); without --mode it selects the learned mode, or "
                           "the dense mode for a dense model")
    mode.add_argument("--classical", action="store_true", help="= --mode classical")
    p.add_argument("--mode", choices=("classical", "learned", "combined", "dense"), default=None,
                   help="classical: RGB local-map registration (no model); learned: the model's coarse-to-fine matching; "
                        "dense: learned features on the classical window, NLL-trained (`bevloc train-dense`); combined: the "
                        "classical matcher and the model's (dense, or the learned one with a chip --checkpoint), each registration "
                        "gated on its own (default: combined with the shipped dense model, the best on the real development "
                        "places; README 'Modes on real imagery')")
    p.add_argument("--backend", choices=("auto", "torch", "onnx"), default="auto",
                   help="learned mode: run the networks with torch or ONNX Runtime (CPU); auto = torch when it is installed, "
                        "else onnx (an ONNX export given as --checkpoint always runs on onnx); dense and combined modes: the shipped dense model "
                        "runs on onnx unless torch is asked for, a --checkpoint .safetensors on torch")
    from ..config import preset_names

    p.add_argument("--preset", metavar="NAME", choices=preset_names(), default=None,
                   help=f"named LocalizerConfig preset: {' | '.join(preset_names())} (default: the defaults, i.e. 'default'; "
                        "README 'Configuration' says what each changes)")
    p.add_argument("--config", metavar="FILE", default=None,
                   help="YAML/JSON overrides of LocalizerConfig ({classical: ..., learned: ..., dense: ..., fusion: ...}), applied on top "
                        "of --preset; the fusion flags below win over both")
    p.add_argument("--rgb-topic", help="colour image topic (Image or CompressedImage; default TartanDrive's)")
    p.add_argument("--depth-topic", help="depth topic registered to the colour image (32FC1 m, 16UC1 mm, compressedDepth)")
    p.add_argument("--camera-info-topic", help="CameraInfo of the colour image")
    p.add_argument("--odom-topic", help="nav_msgs/Odometry topic ('none': use the built-in RGB-D visual odometry)")
    p.add_argument("--gps-topic", help="sensor_msgs/NavSatFix topic")
    p.add_argument("--gt", help="ground-truth trajectory (TUM) for the metrics summary")
    p.add_argument("--gt-crs", metavar="CRS", default=None, help="CRS of --gt (default: the map file's own CRS)")
    p.add_argument("--output-crs", metavar="CRS", default=None,
                   help="CRS of the written trajectories, e.g. EPSG:4326 (default: the map file's own CRS; "
                        "the localizer itself works in true metres, see README 'Maps')")
    p.add_argument("--max-frames", type=int, help="stop after this many frames")
    p.add_argument("--volumes", type=int, default=4, help="correlation-volume pictures to write (default 4)")
    p.add_argument("--rerun", metavar="RUN.rrd", default=None,
                   help="also write a rerun recording of the run (camera, BEV, aerial crop, correlation volume, trajectories "
                        "over the map, scores) with its layout; open it with `bevloc view RUN.rrd` (needs bevloc[viz])")
    from ..fusion.args import add_arguments as fusion_args

    fusion_args(p)


def run(args: argparse.Namespace) -> int:
    from .._paths import output_dir
    from ..fusion.args import config_from_args
    from ..io import TopicConfig
    from .localizer import LocalizerConfig, load_localizer_config
    from .run import load_model_for, localize_bag, mode_from_args

    output_dir(args.out)  # before the model loads: a bad --out is a one-line error
    topics = TopicConfig().with_overrides(image=args.rgb_topic, depth=args.depth_topic, camera_info=args.camera_info_topic,
                                          odometry=args.odom_topic, gps=args.gps_topic)
    if args.odom_topic == "none":
        topics = dataclasses.replace(topics, odometry=None)
    base = load_localizer_config(args.config, preset=args.preset) if args.config or args.preset else LocalizerConfig()
    cfg = dataclasses.replace(base, fusion=config_from_args(args, base.fusion))
    mode = mode_from_args(args)
    model = load_model_for(args)
    explicit = {"image": args.rgb_topic, "depth": args.depth_topic, "camera_info": args.camera_info_topic,
                "odometry": None if args.odom_topic == "none" else args.odom_topic, "gps": args.gps_topic}
    summary = localize_bag(args.bag, args.map, args.out, cfg, model=model, topics=topics, gt=args.gt,
                           max_frames=args.max_frames, volumes=args.volumes, explicit_topics=explicit,
                           output_crs=args.output_crs, gt_crs=args.gt_crs, rerun=args.rerun, mode=mode)
    print(f"localized {summary['frames']} frames in {summary['seconds']:.1f} s ({summary['frames_per_second']} frames/s, "
          f"{summary['mode']} mode{'' if model is None else ', ' + model.name + ' backend'}); wrote {args.out}/trajectory.tum, trajectory.csv, registrations.csv, trajectory.png, summary.json"
          + (f"; recording {args.rerun}" if args.rerun else ""))
    dup = summary.get("reader", {}).get("duplicates_dropped", 0)
    if dup:
        print(f"dropped {dup} exact duplicate image/depth messages (same topic, stamp and data: merged bags?); "
              "counted in summary.json reader.duplicates_dropped")
    if "metrics_vs_ground_truth" in summary:
        mt = summary["metrics_vs_ground_truth"]
        print(f"APE RMSE: BEVLoc {mt['bevloc']['ape_rmse']:.2f} m, odometry only {mt['odometry']['ape_rmse']:.2f} m")
        ri = summary["registration_integrity"]["all"]
        if ri["registrations"]:
            print(f"accepted registrations beyond 3 sigma of their covariance: {100 * ri['beyond_share']:.1f} % "
                  f"({ri['beyond']} of {ri['registrations']}; median error {ri['median_error_m']:.2f} m)")
    return 0
