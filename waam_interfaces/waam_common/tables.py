"""Plain-text tables shared by the command-line jobs (no ROS imports)."""
from typing import Iterable


def format_table(headers: Iterable[str], rows: Iterable[Iterable[str]]) -> str:
    """Markdown pipe table with padded columns (readable as plain text too)."""
    table = [list(headers)] + [list(r) for r in rows]
    widths = [max(len(r[j]) for r in table) for j in range(len(table[0]))]

    def line(cells):
        return '| ' + ' | '.join(c.ljust(w) for c, w in zip(cells, widths)) + ' |'

    sep = '|' + '|'.join('-' * (w + 2) for w in widths) + '|'
    return '\n'.join([line(table[0]), sep] + [line(r) for r in table[1:]])
