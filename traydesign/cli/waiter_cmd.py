"""``traydesign waiter``: tools of the robot waiter (``label-coco``: hand-up labels from COCO-Pose)."""

from __future__ import annotations

from .common import path_arg, print_json


def register(sub) -> None:
    p = sub.add_parser("waiter", help="robot-waiter tools (hand-up/hand-down labels from COCO-Pose)",
                       description="Tools of the interactive robot waiter; the demo itself is "
                                   "'traydesign demo waiter'.")
    wsub = p.add_subparsers(dest="tool", required=True, metavar="TOOL", parser_class=type(p))
    c = wsub.add_parser(
        "label-coco", help="YOLO segmentation labels (hand-down 0, hand-up 1) from a COCO keypoints file",
        description="Label each person of a COCO-Pose annotation file hand-up (a visible wrist above the mean "
                    "height of the visible nose/eye/ear keypoints) or hand-down, and write one YOLO segmentation "
                    "label file per image (OUT/labels/<stem>.txt) and OUT/hand_gesture.yaml. Crowd instances and "
                    "instances without a visible head keypoint are skipped and counted. The whole file is checked "
                    "before anything is written (at most 256 MiB, nested at most 32 levels deep). OUT/labels "
                    "belongs to this command: it is replaced as a whole, so a re-run leaves no label of an earlier "
                    "one, and a failure leaves it as it was; the rest of OUT (images/) is left alone. OUT/labels "
                    "and OUT/hand_gesture.yaml must be new or written by label-coco (the YAML's first line says so).")
    c.add_argument("--annotations", type=path_arg("annotations"), required=True, metavar="FILE", help="COCO keypoints JSON (person_keypoints_*.json)")
    c.add_argument("--out", type=path_arg("out"), required=True, metavar="DIR",
                   help="dataset folder: labels/ (replaced as a whole) and hand_gesture.yaml are written into it")
    c.add_argument("--json", action="store_true", help="print one JSON object")
    c.set_defaults(func=run)


def run(args) -> int:
    from ..waiter.coco import check_out, label_coco

    check_out(args.out)  # before the file is read
    res = label_coco(args.annotations, args.out)
    if args.json:
        print_json(res)
        return 0
    print(f"{res['images']} images, {res['instances']} instances: {res['hand_up']} hand-up, {res['hand_down']} "
          f"hand-down, skipped {res['skipped_no_head']} without a visible head and {res['skipped_crowd']} crowd; "
          f"{res['files']} label files in {args.out}")
    return 0
