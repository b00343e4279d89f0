"""The one table format of the Python benchmarks: a header row, a rule, then the rows, as a
Markdown table with columns padded to their widest cell (bench/README.md quotes them as printed)."""
import sys


def print_table(lines, out=sys.stdout):
    """Print `lines` (the header first, then the rows; any values, shown with str) to `out`."""
    widths = [max(len(str(line[i])) for line in lines) for i in range(len(lines[0]))]
    fmt = "| " + " | ".join("{:<%d}" % w for w in widths) + " |"
    print(fmt.format(*lines[0]), file=out)
    print("|" + "|".join("-" * (w + 2) for w in widths) + "|", file=out)
    for line in lines[1:]:
        print(fmt.format(*line), file=out)
