"""Pipelined throughput and latency on the bench's medley-cluttered clip at 100k, for the tree on PYTHONPATH.
Usage: PYTHONPATH=<tree> taskset -c 0,1 python pipe.py SPLIT[,SPLIT...]"""
import sys

from colorglove.runtime.pipelined import run_pipelined

if __name__ == "__main__":  # spawn re-imports this module in the child
    clip = "/work/main/bench-out/default/clips/medley-cluttered/video.avi"
    for split in sys.argv[1].split(","):
        for drop, fps in ((False, None), (True, 30.0)):
            st = run_pipelined(clip, "/work/main/artifacts", drop=drop, fps=fps, split=split)
            print(split, "drop@30fps" if drop else "every-frame", st.summary(), flush=True)
