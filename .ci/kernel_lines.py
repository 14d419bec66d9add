"""Code lines of the compiled kernels and their plumbing, for the README's speed table.

A code line is a source line that holds a token other than a comment, and is not part of a module,
class or function docstring (blank lines, comments and docstrings are not counted). The files are
the ``_kernels.py`` modules and the trial loop's compiled plumbing (``trial/tick.py``, ``one.py``,
``six.py``; ``teleop/_arena.py`` and ``trial/_kernels.py`` where an older tree has them).

Besides the total it prints the code of the kinds an older tree had, "like for like": the total
without the live sessions' compiled exchange (``live/_kernels.py``) and without the bristle
friction of ``sim/_kernels.py``, both added later by other capabilities, and then without the
compiled world step (the MuJoCo C calls made from compiled code) as well.

    python .ci/kernel_lines.py                  # the working tree
    python .ci/kernel_lines.py 3dfcdd7 HEAD     # commits (or folders holding shared_control/)
"""

from __future__ import annotations

import ast
import io
import subprocess
import sys
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

FILES = ("estimation/_kernels.py", "guidance/_kernels.py", "operator/_kernels.py", "sim/_kernels.py",
         "teleop/_kernels.py", "teleop/_arena.py", "trial/_kernels.py", "trial/tick.py", "trial/one.py",
         "trial/six.py", "uncertainty/_kernels.py", "vision/_kernels.py", "live/_kernels.py")

#: Top-level names of ``sim/_kernels.py`` by part (names an older or newer tree lacks count 0).
PARTS = {
    "bristle friction": ("PATCH", "FRICTION", "_relax", "bristle_release", "bristle_friction", "_bristle_tick"),
    "compiled world step": ("_voidptr", "_at", "_call", "_setjmp", "_longjmp", "C_API", "STEP_ARGS", "world_step",
                            "_ticks", "loop_step", "entry_point", "_GUARD", "_GUARD_SYMBOL", "_GUARD_MSG",
                            "_guard_addr", "_handler", "error_guard"),
}


def code_lines(src: str) -> int:
    """Lines of ``src`` holding a token that is not a comment, outside docstrings."""
    doc: set[int] = set()
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                doc.update(range(body[0].lineno, (body[0].end_lineno or body[0].lineno) + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type not in skip:
            lines.update(n for n in range(tok.start[0], tok.end[0] + 1) if n not in doc)
    return len(lines)


def part_lines(src: str, names: tuple[str, ...]) -> int:
    """Code lines of the top-level statements of ``src`` that define one of ``names``."""
    text = src.splitlines()
    total = 0
    for node in ast.parse(src).body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            defined = {node.name}
        elif isinstance(node, ast.Assign):
            defined = {t.id for t in ast.walk(node) if isinstance(t, ast.Name) and isinstance(t.ctx, ast.Store)}
        else:
            continue
        if defined & set(names):
            start = min([node.lineno] + [d.lineno for d in getattr(node, "decorator_list", [])])
            total += code_lines("\n".join(text[start - 1:node.end_lineno]))
    return total


def read(ref: str, name: str) -> str | None:
    """The file ``shared_control/<name>`` of a folder or a commit; None if it has none."""
    folder = Path(ref)
    if folder.is_dir():
        path = folder / "shared_control" / name
        return path.read_text() if path.exists() else None
    out = subprocess.run(["git", "-C", str(ROOT), "show", f"{ref}:shared_control/{name}"], capture_output=True,
                         text=True)
    return out.stdout if out.returncode == 0 else None


def main(refs: list[str]) -> None:
    refs = refs or [str(ROOT)]
    totals = dict.fromkeys(refs, 0)
    parts = {r: dict.fromkeys(PARTS, 0) for r in refs}
    live = dict.fromkeys(refs, 0)
    print(f"{'file':32s}" + "".join(f"{r[-12:]:>13s}" for r in refs))
    for name in FILES:
        row = []
        for r in refs:
            src = read(r, name)
            n = code_lines(src) if src else 0
            totals[r] += n
            if name == "live/_kernels.py":
                live[r] = n
            if name == "sim/_kernels.py" and src:
                for part, names in PARTS.items():
                    parts[r][part] = part_lines(src, names)
            row.append(f"{n:13d}")
        print(f"{name:32s}" + "".join(row))
    print(f"{'total':32s}" + "".join(f"{totals[r]:13d}" for r in refs))
    for part in PARTS:
        print(f"{'  of which ' + part:32s}" + "".join(f"{parts[r][part]:13d}" for r in refs))
    print(f"{'  of which live exchange':32s}" + "".join(f"{live[r]:13d}" for r in refs))
    like = {r: totals[r] - live[r] - parts[r]["bristle friction"] for r in refs}
    print(f"{'like for like':32s}" + "".join(f"{like[r]:13d}" for r in refs))
    print(f"{'  and without world step':32s}"
          + "".join(f"{like[r] - parts[r]['compiled world step']:13d}" for r in refs))


if __name__ == "__main__":
    main(sys.argv[1:])
