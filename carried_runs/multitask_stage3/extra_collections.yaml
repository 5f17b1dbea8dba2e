# Stage 3 of the multi-task Table 7 run (docs/model.md, "The third stage"): the main job's
# demonstrations, trained on by both models beside the 20 of every task
# (scripts/table7_ablation.py --extra-collections; collect's arguments, the script adds
# --workers, --domain-id, --nerf-views 8 --nerf-every 10 and --out). The same two collections
# as the shipped main-job checkpoint's (carried_runs/push_buttons_pool160: collect_index.json
# and collect_counterpart_index.json): 160 layouts of the four single-button variations, each
# with one distractor of another trained colour, and the same 160 scenes with that colour named.
push_buttons_pool160: [--task, push_buttons, --variations, 1, 3, 4, 5, --episodes, 160,
                       --distractor-pool, lime, gray, azure, orange]
push_buttons_pool160_counterpart: [--task, push_buttons, --variations, 1, 3, 4, 5,
                                   --episodes, 160, --distractor-pool, lime, gray, azure,
                                   orange, --counterpart]
