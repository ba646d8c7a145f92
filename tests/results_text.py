"""results.md as a comparison between two runs of one study reads it: its rows, not its timings."""


def without_cpu(results: str) -> str:
    """results.md before its CPU section, each table's trailing CPU-h column dropped (a timing, not a result)."""
    lines, in_cpu_table = [], False
    for line in results.split("## CPU time")[0].splitlines():
        in_cpu_table = line.endswith("| CPU-h |") or (in_cpu_table and line.startswith("|"))
        lines.append(line.rsplit("|", 2)[0] if in_cpu_table else line)
    return "\n".join(lines)
