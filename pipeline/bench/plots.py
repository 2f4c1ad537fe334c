"""The benchmark's pictures (matplotlib, Agg) and its Markdown report.

Every plot function takes plain report data (``colorglove.pipeline.bench.report`` sections),
writes one PNG and returns its path; ``write_markdown`` turns the JSON report
into ``report.md`` with the paper's numbers beside ours.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

VARIANT_LABELS = {"nn": "blended NN", "ik": "+ IK", "ik_smooth": "+ IK + smoothing",
                  "refined": "+ IK + label refinement + smoothing"}
VARIANT_COLOURS = {"nn": "tab:gray", "ik": "tab:blue", "ik_smooth": "tab:green", "refined": "tab:purple"}
DPI = 110


def _save(fig, path: Path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def _num(x) -> float:
    return float("nan") if x is None else float(x)


def coverage(rows: list[dict], path: Path) -> Path:
    """Figure 8: mean NN pose distance (mm) and image distance against database size, log x."""
    n = [r["database_size"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    axes[0].plot(n, [r["pose_nn_mm"] for r in rows], "o-", label="mean")
    axes[0].plot(n, [r.get("pose_nn_mm_p95") for r in rows], "s--", alpha=0.6, label="95th percentile")
    axes[0].set_ylabel("NN pose distance (RMS vertex, mm)")
    axes[0].legend()
    axes[1].plot(n, [_num(r["image_nn"]) for r in rows], "o-", color="tab:orange", label="mean")
    axes[1].plot(n, [_num(r.get("image_nn_p95")) for r in rows], "s--", color="tab:orange", alpha=0.6,
                 label="95th percentile")
    axes[1].set_ylabel("NN image distance (tiny pixels)")
    axes[1].legend()
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("database size")
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle("Coverage of held-out poses (paper Figure 8)")
    return _save(fig, path)


def coverage_by_database(series: dict[str, list[dict]], path: Path) -> Path:
    """Figure 8 continued: mean NN pose and image distance against size, one line per built database
    (``{label: coverage rows}``), log x."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for label, rows in series.items():
        n = [r["database_size"] for r in rows]
        axes[0].plot(n, [r["pose_nn_mm"] for r in rows], "o-", label=label)
        axes[1].plot(n, [_num(r["image_nn"]) for r in rows], "o-", label=label)
    axes[0].set_ylabel("mean NN pose distance (RMS vertex, mm)")
    axes[1].set_ylabel("mean NN image distance (tiny pixels)")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("database size")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("Coverage of held-out poses by database (paper Figure 8, continued)")
    return _save(fig, path)


def retrieval(ret: dict, paper: dict, n_database: int, path: Path) -> Path:
    """Figure 9: mean (+- std) rank of the true neighbour against code length, log y, paper's point marked."""
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    bits = np.array(ret["bits"])
    mean, std = np.array(ret["mean_rank"]), np.array(ret["std_rank"])
    ax.errorbar(bits, mean, yerr=[np.minimum(std, mean - 1.0 + 1e-9), std], fmt="o-", capsize=3,
                label=f"ours (N = {n_database:,})")
    ax.errorbar([paper["retrieval_bits"]], [paper["retrieval_mean_rank"]], yerr=[[15.0], [paper["retrieval_std_rank"]]],
                fmt="r*", markersize=12, capsize=3, label="paper (N = 100,000): 16 +- 78")
    ax.axhline(paper["shortlist"], color="k", ls=":", lw=1, label="re-ranked shortlist (300)")
    ax.set_yscale("log")
    ax.set_xlabel("code length (bits)")
    ax.set_ylabel("rank of the true neighbour")
    ax.set_xticks(bits)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Code quality (paper Figure 9)")
    return _save(fig, path)


def _grouped_bars(ax, names: list[str], values: dict[str, list[float]], ylabel: str) -> None:
    x = np.arange(len(names))
    w = 0.8 / max(len(values), 1)
    for i, (v, ys) in enumerate(values.items()):
        ax.bar(x + (i - (len(values) - 1) / 2) * w, [_num(y) for y in ys], w, label=VARIANT_LABELS.get(v, v),
               color=VARIANT_COLOURS.get(v))
    ax.set_xticks(x)
    ax.set_xticklabels(names, rotation=30, ha="right")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)


def _runs(tracking: dict) -> list[str]:
    return [k for k, v in tracking.items() if isinstance(v, dict)]


def _variants(tracking: dict, names: list[str]) -> list[str]:
    """The variants of ``VARIANT_LABELS`` that some clip has (a report older than a variant lacks it)."""
    return [v for v in VARIANT_LABELS if any(v in tracking[n] for n in names)]


def figure11(tracking: dict, path: Path) -> Path:
    """Figure 11: reprojection error and jitter per clip per variant."""
    names = _runs(tracking)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, metric, label in ((axes[0], "reprojection", "reprojection error (px)"),
                              (axes[1], "jitter_mm", "jitter (mm, keypoints)")):
        values = {v: [(tracking[n].get(v) or {}).get(metric) for n in names] for v in _variants(tracking, names)}
        _grouped_bars(ax, names, values, label)
    axes[0].legend(fontsize=8)
    fig.suptitle("Tracking on synthetic clips (paper Figure 11; lower is better)")
    return _save(fig, path)


def truth_errors(tracking: dict, path: Path) -> Path:
    """What the paper could not measure: root-relative MPJPE, wrist and depth error against ground truth."""
    names = _runs(tracking)
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, metric, label in ((axes[0], "mpjpe_mm", "root-relative MPJPE (mm)"),
                              (axes[1], "wrist_mm", "wrist position error (mm)"),
                              (axes[2], "depth_mm", "wrist depth error (mm)")):
        values = {v: [(tracking[n].get(v) or {}).get(metric) for n in names] for v in _variants(tracking, names)}
        _grouped_bars(ax, names, values, label)
    axes[0].axhline(12.0, color="r", ls=":", lw=1, label="target on medley (12 mm)")
    axes[0].legend(fontsize=8)
    fig.suptitle("Errors against synthetic ground truth")
    return _save(fig, path)


def timing(tm: dict, paper: dict, path: Path) -> Path:
    """Median ms per frame and stage against the paper's 50/20/30 ms."""
    stages = ["normalize", "search", "blend", "ik"]
    ours = [tm["stage_ms"].get(s, 0.0) for s in stages]
    theirs = [paper["stage_ms"].get(s, 0.0) for s in stages]
    fig, ax = plt.subplots(figsize=(6, 3.6))
    x = np.arange(len(stages) + 1)
    ax.bar(x - 0.2, ours + [tm["frame_ms_median"]], 0.4, label="ours (median)")
    ax.bar(x + 0.2, theirs + [paper["frame_ms"]], 0.4, label="paper (2.4 GHz Core 2)")
    ax.set_xticks(x)
    ax.set_xticklabels(stages + ["frame"])
    ax.set_ylabel("ms, one thread")
    ax.set_yscale("log")
    ax.grid(True, axis="y", which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Time per frame and stage")
    return _save(fig, path)


def render_rss(series: dict[str, list[tuple[float, float]]], path: Path) -> Path:
    """RSS (MB) of each render worker over a long render."""
    fig, ax = plt.subplots(figsize=(6, 3.4))
    for pid, s in series.items():
        if s:
            t, mb = zip(*s, strict=True)
            ax.plot(t, mb, label=f"worker {pid}")
    ax.set_xlabel("s")
    ax.set_ylabel("RSS (MB)")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Render workers' resident memory over a long render")
    return _save(fig, path)


def contact_sheet(frames: list[tuple[str, np.ndarray]], path: Path, cols: int = 4) -> Path:
    """One frame (BGR) per clip in a grid with the clip's name."""
    n = max(len(frames), 1)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.5 * rows), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (name, bgr) in zip(axes.ravel(), frames, strict=False):
        ax.imshow(bgr[..., ::-1])
        ax.set_title(name, fontsize=9)
    return _save(fig, path)


# --------------------------------------------------------------------------- Markdown


def _f(x, fmt: str = ".1f") -> str:
    return "n/a" if x is None else format(x, fmt)


def write_markdown(r: dict, path: Path) -> Path:
    """report.md from the JSON report: headline, every section's table next to the paper's numbers, plots."""
    m, p = r["machine"], r["paper"]
    L: list[str] = []
    L += [f"# colorglove benchmark: preset `{r['preset']}`{' (quick)' if r.get('quick') else ''}", ""]
    L += [f"Machine: {m['cpu']}, {m['cores']} cores, {_f(m.get('ram_gb'))} GB RAM; {m['os']}; "
          f"Python {m['python']}, numpy {m['numpy']}, OMP_NUM_THREADS={m.get('omp_num_threads')}.  ",
          f"Date {m['date']}; commit `{r['git_commit']}`{' (with uncommitted changes)' if r.get('git_dirty') else ''}.  ",
          f"Database {r['database_size']:,} entries, {r['code_bits']}-bit codes; bench took "
          f"{_f(r.get('total_seconds'), '.0f')} s.", ""]
    later = {k: v for k, v in r["sections"].items() if v.get("git_commit") and v.get("git_commit") != r["git_commit"]}
    if later:
        L += ["Re-run later (`colorglove bench --only`): " + ", ".join(
            f"{k} at `{v['git_commit']}`{' (with uncommitted changes)' if v.get('git_dirty') else ''}"
            for k, v in later.items()) + ".", ""]
    if r["errors"]:
        L += ["**Sections that failed:**", ""] + [f"- {k}: `{v}`" for k, v in r["errors"].items()] + [""]

    tr, tm, ret = r["tracking"], r["timing"], r["retrieval"]
    L += ["## Headline", "", "| measure | ours | paper / target |", "|---|---|---|"]
    med = tr.get("medley") or {}
    if med:
        L.append(f"| medley MPJPE, IK + smoothing (mm) | {_f(med['ik_smooth'].get('mpjpe_mm'))} | target <= 12 (aim 8) |")
        L.append(f"| medley wrist / depth error (mm) | {_f(med['ik_smooth'].get('wrist_mm'))} / "
                 f"{_f(med['ik_smooth'].get('depth_mm'))} | 50-100 mm depth (second camera) |")
    L.append(f"| true NN in top 300 at {ret.get('recall_at_300_bits', r['code_bits'])} bits | "
             f"{_f(ret.get('recall_at_300'), '.3f')} | target >= 0.99 |")
    L.append(f"| search speed-up over brute force | {_f(ret.get('speedup'))}x | paper ~50x |")
    L.append(f"| ms per frame, one thread (median / p95) | {_f(tm.get('frame_ms_median'))} / "
             f"{_f(tm.get('frame_ms_p95'))} | paper ~150; target <= 16.7 (60 fps) |")
    L.append(f"| runtime resident memory (MB) | {_f(r['memory'].get('runtime_rss_mb'), '.0f')} | |")
    L.append(f"| finger-spelling letter accuracy | {_f(r['fingerspelling'].get('letter_accuracy'), '.2f')} | |")
    L.append("")

    b = r["build"]
    L += ["## Build: time and peak memory per stage", "",
          "| stage | seconds | peak RSS (MB) | rebuilt |", "|---|---|---|---|"]
    for s, sec in b["seconds"].items():
        L.append(f"| {s} | {_f(sec)} | {_f(b['peak_mb'].get(s), '.0f')} | {b.get('rebuilt', {}).get(s)} |")
    if b.get("peak_mb_workers"):
        L.append(f"\nRender workers' peak: {_f(b['peak_mb_workers'].get('render'), '.0f')} MB each (largest).")
    L += ["", f"Peak memory: {b.get('peak_mb_method', 'n/a')}.", ""]
    from colorglove.pipeline.bench.cluster_scaling import markdown as scaling_markdown

    L += scaling_markdown(r)

    L += ["## Coverage (Figure 8)", "", "| database size | NN pose distance mean / p95 (mm) | NN image distance mean / p95 |",
          "|---|---|---|"]
    for c in r["coverage"]:
        L.append(f"| {c['database_size']:,} | {_f(c['pose_nn_mm'])} / {_f(c.get('pose_nn_mm_p95'))} | "
                 f"{_f(c['image_nn'], '.2f')} / {_f(c.get('image_nn_p95'), '.2f')} |")
    L += ["", "The paper shows both falling steadily with database size (no table).", "", "![coverage](coverage.png)", ""]

    L += ["## Code quality and search (Figure 9)", ""]
    if ret.get("bits"):
        L += ["| bits | mean rank | std rank | median rank | rank <= 300 | paper |", "|---|---|---|---|---|---|"]
        for i, bits in enumerate(ret["bits"]):
            paper = f"{p['retrieval_mean_rank']:.0f} +- {p['retrieval_std_rank']:.0f}" if bits == p["retrieval_bits"] else ""
            L.append(f"| {bits} | {_f(ret['mean_rank'][i])} | {_f(ret['std_rank'][i])} | {_f(ret['median_rank'][i])} | "
                     f"{_f(ret['recall_at_300_by_bits'][i], '.3f')} | {paper} |")
        L += ["", f"Queries: {ret.get('n_queries')}. First B bits of one {max(ret['bits'])}-bit model "
              f"(matches the database's codes: {ret.get('prefix_matches_database')}).", ""]
    L += [f"Per query, one thread: lookup {_f(ret.get('lookup_ms'), '.2f')} ms, brute force "
          f"{_f(ret.get('bruteforce_ms'), '.1f')} ms, speed-up {_f(ret.get('speedup'))}x (paper ~50x); "
          f"the fast path returns the brute-force nearest neighbour for {_f(ret.get('fast_path_exact_rate'), '.3f')} of queries.",
          "", "![retrieval](retrieval.png)", ""]

    L += ["## Tracking against ground truth (Figure 11 and beyond)", "",
          "Reprojection: RMS pixels between observed patch centroids and the pose's corresponding vertices "
          "(the paper's Figure 11 uses the tiny-image distance, 0-6 px). Jitter: RMS distance of the keypoints "
          "to their 5-frame local average (the paper: mesh vertices, 0-40 mm).", "",
          "| clip | variant | MPJPE (mm) | wrist (mm) | depth (mm) | jitter (mm) | reprojection (px) | found |",
          "|---|---|---|---|---|---|---|---|"]
    for name, res in tr.items():
        if not isinstance(res, dict):
            L.append(f"| {name} | - | not run | | | | | |")
            continue
        for v in [v for v in VARIANT_LABELS if v in res]:
            x = res[v]
            L.append(f"| {name} | {VARIANT_LABELS[v]} | {_f(x.get('mpjpe_mm'))} | {_f(x.get('wrist_mm'))} | "
                     f"{_f(x.get('depth_mm'))} | {_f(x.get('jitter_mm'))} | {_f(x.get('reprojection'), '.2f')} | "
                     f"{_f(x.get('found_rate'), '.2f')} |")
    L += ["", "![figure 11](figure11.png)", "", "![errors against truth](tracking_truth.png)", ""]
    if r.get("accuracy"):
        from colorglove.pipeline.bench.accuracy import markdown as accuracy_markdown

        L += accuracy_markdown(r)
    if r.get("crop"):
        L += ["Crop against the true labels' crop (every 5th frame): *off* when the centre is more than "
              "0.25 of the true half side away or the size differs by more than 25%.", "",
              "| clip | frames | crop off | centre error median / p90 (of half side) | abs log size ratio median / p90 |",
              "|---|---|---|---|---|"]
        crops = list(r["crop"].items()) + [(f"finger spelling, {bg}", v)
                                           for bg, v in (r.get("fingerspelling", {}).get("crop") or {}).items()]
        for name, c in crops:
            L.append(f"| {name} | {c.get('frames')} | {_f(c.get('off_rate'), '.3f')} | "
                     f"{_f(c.get('centre_error_median'), '.3f')} / {_f(c.get('centre_error_p90'), '.3f')} | "
                     f"{_f(c.get('size_error_median'), '.3f')} / {_f(c.get('size_error_p90'), '.3f')} |")
        L.append("")

    L += ["## Timing", "", "| stage | median ms | p95 ms | paper ms |", "|---|---|---|---|"]
    for s, v in tm.get("stage_ms", {}).items():
        L.append(f"| {s} | {_f(v, '.2f')} | {_f(tm.get('stage_ms_p95', {}).get(s), '.2f')} | "
                 f"{_f(p['stage_ms'].get(s) if s != 'total' else p['frame_ms'], '.0f')} |")
    ref = tm.get("refined") or {}
    if ref:
        L += ["", f"With the label refinement on (`track.label_refine_rounds` = {ref['options'].get('label_refine_rounds')}, "
              f"off by default), the same frames right after: {_f(ref.get('frame_ms_median'), '.2f')} ms per frame, "
              f"of which the refinement {_f(ref.get('refine_ms_median'), '.2f')} (p95 {_f(ref.get('refine_ms_p95'), '.2f')})."]
    L += ["", f"Single thread: {_f(tm.get('fps_single'))} frames per second ({tm.get('note', '')}).  ",
          f"Pipelined: {_f(tm.get('pipelined_fps'))} fps at {_f(tm.get('pipelined_latency_ms'))} ms latency "
          f"(paper: {p['pipelined_fps']:.0f} Hz at {p['pipelined_latency_ms']:.0f} ms on four cores).", "",
          "![timing](timing.png)", ""]
    from colorglove.pipeline.bench import peer

    L += peer.markdown(r)

    rd = r.get("rendering", {})
    L += ["## Rendering", ""]
    if rd:
        lr = rd.get("long_render", {})
        L += [f"Build render: {_f(rd.get('entries_per_s_build'))} entries/s; long render of {lr.get('entries')} entries "
              f"with {lr.get('workers')} workers: {_f(lr.get('entries_per_s'))} entries/s, worker RSS max "
              f"{_f(lr.get('rss_max_mb'), '.0f')} MB, growth first to last quarter {_f(lr.get('rss_growth_mb'), '.1f')} MB.", ""]
        gl = rd.get("gl", {})
        L += ["| platform | FaceId 128 ms | FaceId 160 ms | Shaded 640x480 ms |", "|---|---|---|---|"]
        for plat in ("osmesa", "egl"):
            g = gl.get(plat, {})
            if "error" in g:
                L.append(f"| {plat} | failed: {g['error'][:80]} | | |")
            elif g:
                L.append(f"| {plat} | {_f(g.get('face_id_128x128_ms'), '.2f')} | {_f(g.get('face_id_160x160_ms'), '.2f')} | "
                         f"{_f(g.get('shaded_640x480_ms'), '.1f')} |")
        if gl.get("pool"):
            L.append(f"\n2 spawned OSMesa workers: {_f(gl['pool'].get('pool_face_id_128x128_ms_per_image'), '.2f')} ms per image.")
        L += ["", "![render workers' memory](render_rss.png)", "", "![one frame per clip](contact_sheet.png)", ""]

    fs = r.get("fingerspelling", {})
    if fs.get("letter_accuracy") is not None:
        L += ["## Finger spelling (SPEC section 9)", "",
              f"{fs.get('n_words')} signed words ({fs.get('n_letters')} letters) on {', '.join(fs.get('backgrounds', []))} "
              f"backgrounds, rendered, tracked and transcribed.  Letter accuracy "
              f"**{_f(fs.get('letter_accuracy'), '.3f')}** (1 - (S + D + I) / N: {fs.get('substitutions')} substitutions, "
              f"{fs.get('deletions')} deletions, {fs.get('insertions')} insertions; target >= 0.90); "
              f"{fs.get('words_correct')} of {fs.get('n_words')} words exactly right.  With the canonical "
              f"shapes alone (no tracked exemplars): {_f(fs.get('letter_accuracy_canonical_only'), '.3f')}.  By background: "
              + ", ".join(f"{bg} {_f(v.get('letter_accuracy'), '.3f')} ({v.get('words_correct')}/{v.get('n_words')} words)"
                          for bg, v in sorted(fs.get("by_background", {}).items())) + ".", "",
              _recognizer_line(fs), "",
              "| letters the paper failed on | " + " | ".join(fs.get("hard_letters", {})) + " |",
              "|---|" + "---|" * len(fs.get("hard_letters", {})),
              "| per-letter accuracy | " + " | ".join(_f(v, '.2f') for v in fs.get("hard_letters", {}).values()) + " |", "",
              "Every letter: " + ", ".join(f"{k} {_f(v, '.2f')}" for k, v in sorted(fs.get("per_letter", {}).items())) + ".",
              "", "![confusion](fingerspelling/confusion.png)", ""]

    L += _app_sections(r)
    if r["notes"]:
        L += ["## Notes", ""] + [f"- {k}: {v}" for k, v in r["notes"].items()] + [""]
    L += ["## Section wall times", "", "| section | seconds | ok |", "|---|---|---|"]
    L += [f"| {k} | {_f(v.get('seconds'))} | {v.get('ok')} |" for k, v in r["sections"].items()]
    path = Path(path)
    path.write_text("\n".join(L) + "\n")
    return path


def _recognizer_line(fs: dict) -> str:
    """Which recognizer the headline used, the other's figure on the same frames, and their cost."""
    cost = fs.get("recognizer_ms_per_frame") or {}
    used = "the letter library and the learnt letter model" if fs.get("letter_model") else "the letter library alone"
    line = (f"Read by {used}; on the same tracked frames the library alone reads "
            f"{_f(fs.get('letter_accuracy_library'), '.3f')} and library + model {_f(fs.get('letter_accuracy_model'), '.3f')}.")
    if cost:
        line += (f"  Recognizer CPU per frame: library {_f(cost.get('library'), '.2f')} ms, library + model "
                 f"{_f(cost.get('model'), '.2f')} ms ({cost.get('frames')} frames).")
    return line


def _app_sections(r: dict) -> list[str]:
    """Markdown of the sections the applications and the software kit add (each only when measured)."""
    L: list[str] = []
    conf = r.get("confidence") or {}
    if conf.get("frames"):
        L += ["## Confidence (reliability)", "",
              f"{conf['frames']} frames with a glove seen on {', '.join(conf.get('clips', []))}; "
              f"{conf.get('frames_above_half')} above 0.5, of which {_f(conf.get('good_rate_above_half'), '.2f')} have "
              f"MPJPE < 20 mm; expected calibration error {_f(conf.get('ece'), '.3f')}; frames under "
              f"{_f(conf.get('min_confidence'), '.2f')} are reported as no hand.", "",
              "| predicted | observed | frames |", "|---|---|---|"]
        L += [f"| {_f(b['predicted'], '.2f')} | {_f(b['observed'], '.2f')} | {b['count']} |"
              for b in conf.get("bins", []) if b.get("count")]
        ref = conf.get("refined") or {}
        if ref.get("frames"):
            L += ["", f"With the label refinement on (the `refined` variant; `confidence.MODEL_REFINED`): "
                  f"{ref['frames']} frames, {ref.get('frames_above_half')} above 0.5, of which "
                  f"{_f(ref.get('good_rate_above_half'), '.2f')} under 20 mm; {_f(ref.get('good_rate'), '.2f')} of all "
                  f"under 20 mm; expected calibration error {_f(ref.get('ece'), '.3f')}."]
        L += ["", "![reliability](confidence_reliability.png)", ""]
    from colorglove.pipeline.bench.scale import markdown as scale_markdown

    L += scale_markdown(r)
    faults = r.get("faults") or {}
    if faults.get("after"):
        L += ["## Never confidently wrong", "", "| | plausibility checks off | on |", "|---|---|---|"]
        for key, label in (("glove_scenes", "random glove-coloured scenes reported as a found hand"),
                           ("empty_scenes", "empty scenes reported as a found hand")):
            before, after = faults["before"].get(key, {}), faults["after"].get(key, {})
            L.append(f"| {label} | {before.get('found')} of {before.get('scenes')} | "
                     f"{after.get('found')} of {after.get('scenes')} |")
        L += ["", f"Plausibility checks: {_f(faults.get('plausibility_us'), '.1f')} us per frame.", ""]
    for name, title in (("walk", "Walk application"), ("blocks", "Blocks application")):
        sec = r.get(name) or {}
        if sec:
            L += [f"## {title}", "", "```", json.dumps(sec, indent=1, default=str)[:4000], "```", ""]
    sdk = (r.get("sdk") or {}).get("live_costs") or {}
    if sdk:
        L += ["## Live outputs: cost per frame", "",
              "Tracking thread: median wall and CPU ms per frame; process: CPU ms per frame of every thread "
              "the output adds (the window's thread, the WebSocket server, libraries' own threads: a window's "
              "`added_cpu_ms`); X server: Xvfb's CPU ms per frame.", "",
              "| output | median ms | thread CPU ms | process CPU ms | X server CPU ms | note |", "|---|---|---|---|---|---|"]
        def cell(v: dict, key: str) -> str:  # blank where an entry has no such figure
            return "" if v.get(key) is None else format(v[key], ".2f")

        for k, v in sdk.items():
            v = v if isinstance(v, dict) else {}
            note = v.get("skipped") or (f"{v['shown']} of {v['frames']} frames shown" if "shown" in v else "")
            if "backend" in v and not v.get("skipped"):  # the window entries: which window, its per-part CPU
                note = (f"{v['backend']}: {note}, {_f(v.get('display_fps'), '.1f')} pictures/s; window thread "
                        f"{_f(v.get('window_cpu_ms'), '.2f')} (draw {_f(v.get('draw_cpu_ms'), '.2f')}, present "
                        f"{_f(v.get('present_cpu_ms'), '.2f')}, events {_f(v.get('events_cpu_ms'), '.2f')}), "
                        f"other threads {_f(v.get('other_cpu_ms'), '.2f')} ms")
            process = "added_cpu_ms" if v.get("added_cpu_ms") is not None else "cpu_ms"  # a window: every thread
            L.append(f"| {k} | {cell(v, 'median_ms')} | {cell(v, 'thread_cpu_ms')} | {cell(v, process)} | "
                     f"{cell(v, 'xvfb_cpu_ms')} | {note} |")
        L.append("")
    return L
