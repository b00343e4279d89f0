"""workcell.environment: is this machine set up as the project says — the Python packages of
`.venv/` against the lock, and the Debian packages against their list.

    python -m workcell.environment [--venv DIR] [--lock FILE ...] [--debian-list FILE]
    python -m workcell.environment --extras          (the names setup uninstalls, one a line)

One place for what "set up" means: `tools/workcell setup` installs exactly the lock and then
removes what this module calls extra; `tools/workcell doctor` and `tools/workcell setup --check`
print its report; a test holds the running interpreter to it. A lock is what the resolver wrote
(`tools/workcell lock`): `name==version` lines, each with its hashes, and nothing floating.

A distribution is
* missing: in a required lock, not installed;
* wrong: installed at another version than a lock pins;
* extra: installed and in no lock at all (an optional lock, such as the benchmarks' references,
  allows its packages without requiring them).
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REQUIREMENTS = ROOT / "requirements.txt"
LOCK = ROOT / "requirements.lock"
OPTIONAL_LOCK = ROOT / "bench" / "requirements-optional.lock"
DEBIAN_LIST = ROOT / "tools" / "debian-packages.txt"

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([A-Za-z0-9.+!_-]+)\s*(?:\\|;.*)?$")


class LockError(ValueError):
    """A lock file that is not a complete pin list; the message names the file and line."""


def normalize(name: str) -> str:
    """PEP 503's form of a distribution name: `PyYAML`, `pyyaml` and `py_yaml` are one package."""
    return re.sub(r"[-_.]+", "-", name).lower()


def read_lock(path: Path) -> dict[str, str]:
    """{normalized name: version} of a lock; raises LockError on a line that pins nothing exactly.

    Continuation lines (`--hash=...`) and comments belong to the pin above them."""
    pins: dict[str, str] = {}
    try:
        lines = Path(path).read_text().splitlines()
    except OSError as e:
        raise LockError(f"{path}: cannot read the lock ({e.strerror})") from None
    for number, line in enumerate(lines, 1):
        text = line.strip()
        if not text or text.startswith("#") or text.startswith("--hash="):
            continue
        match = _PIN.match(text)
        if not match:
            raise LockError(f"{path}:{number}: not an exact pin 'name==version': {text[:80]!r}")
        name = normalize(match.group(1))
        if name in pins:
            raise LockError(f"{path}:{number}: {match.group(1)} is pinned twice")
        pins[name] = match.group(2)
    if not pins:
        raise LockError(f"{path}: the lock pins nothing")
    return pins


def installed(site_packages: list[str] | None = None) -> dict[str, str]:
    """{normalized name: version} of the distributions in `site_packages` (default: this
    interpreter's sys.path)."""
    found: dict[str, str] = {}
    for dist in importlib.metadata.distributions(path=site_packages or sys.path):
        name = dist.metadata["Name"]
        if name:  # a half-removed distribution has metadata without a name
            found.setdefault(normalize(name), dist.version)
    return found


@dataclasses.dataclass
class Drift:
    missing: list[str]                       # name==version in a required lock, not installed
    wrong: list[tuple[str, str, str]]        # (name, installed, locked)
    extra: list[str]                         # name==version installed, in no lock

    def __bool__(self):
        return bool(self.missing or self.wrong or self.extra)

    def lines(self) -> list[str]:
        return ([f"missing: {p}" for p in self.missing]
                + [f"wrong version: {n}=={have} installed, the lock pins {want}" for n, have, want in self.wrong]
                + [f"not in the lock: {p}" for p in self.extra])


def drift(required: dict[str, str], have: dict[str, str], optional: dict[str, str] | None = None) -> Drift:
    """How `have` differs from the `required` lock, with `optional`'s packages allowed."""
    optional = optional or {}
    missing = sorted(f"{n}=={v}" for n, v in required.items() if n not in have)
    wrong, extra = [], []
    for name, version in sorted(have.items()):
        locked = required.get(name, optional.get(name))
        if locked is None:
            extra.append(f"{name}=={version}")
        elif locked != version:
            wrong.append((name, version, locked))
    return Drift(missing, wrong, extra)


def stale_pins(requirements: dict[str, str], lock: dict[str, str]) -> list[str]:
    """The direct requirements the lock does not pin as asked: an edit of requirements.txt
    without `tools/workcell lock` after it."""
    return [f"{n}=={v} (the lock has {lock[n] if n in lock else 'none'})"
            for n, v in sorted(requirements.items()) if lock.get(n) != v]


def uninstall_list(d: Drift, required: dict[str, str]) -> list[str]:
    """What setup removes after installing the required lock: every distribution no lock has, and
    an optional lock's package at another version than it pins (installing the required lock
    corrects the versions of its own packages, not of those)."""
    return [p.split("==")[0] for p in d.extra] + [name for name, _, _ in d.wrong if name not in required]


def read_debian_list(path: Path = DEBIAN_LIST) -> list[str]:
    packages = []
    for line in Path(path).read_text().splitlines():
        packages += line.split("#", 1)[0].split()
    return packages


def missing_debian_packages(packages: list[str]) -> list[str] | None:
    """The listed packages dpkg does not have installed; None where there is no dpkg."""
    if not shutil.which("dpkg-query"):
        return None
    out = subprocess.run(["dpkg-query", "-W", "-f=${Package} ${db:Status-Abbrev}\n", *packages],
                         capture_output=True, text=True).stdout
    ok = {line.split()[0].split(":")[0] for line in out.splitlines() if line.split()[1:2] == ["ii"]}
    return [p for p in packages if p not in ok]


def site_packages_of(venv: Path) -> list[str]:
    return [str(p) for p in sorted(Path(venv).glob("lib/python3*/site-packages"))]


def report(venv: Path | None, lock: Path = LOCK, optional_lock: Path | None = OPTIONAL_LOCK,
           debian_list: Path = DEBIAN_LIST, requirements: Path = REQUIREMENTS) -> tuple[list[tuple[str, str, str]], bool]:
    """The check's lines as (status, what, detail) and whether the set-up is complete."""
    rows, ok = [], True
    missing_deb = missing_debian_packages(read_debian_list(debian_list))
    if missing_deb is None:
        rows.append(("WARN", "Debian packages", "no dpkg-query on this host: not checked"))
    elif missing_deb:
        ok = False
        rows.append(("FAIL", "Debian packages", f"missing: {' '.join(missing_deb)} (tools/workcell setup installs them)"))
    else:
        rows.append(("OK", "Debian packages", f"all {len(read_debian_list(debian_list))} of {debian_list.name}"))
    try:
        required = read_lock(lock)
        optional = read_lock(optional_lock) if optional_lock and Path(optional_lock).exists() else {}
        stale = stale_pins(read_lock(requirements), required) if Path(requirements).exists() else []
    except LockError as e:
        return rows + [("FAIL", "Python lock", str(e))], False
    if stale:
        ok = False
        rows.append(("FAIL", "Python lock", f"{lock.name} is older than {Path(requirements).name} "
                                            f"(tools/workcell lock makes it anew): {'; '.join(stale)}"))
    have = installed(site_packages_of(venv) if venv else None)
    d = drift(required, have, optional)
    where = Path(venv or sys.prefix).resolve()
    where = f"{where.relative_to(ROOT)}/" if where.is_relative_to(ROOT) else str(where)
    if d:
        ok = False
        rows.append(("FAIL", "Python packages", f"{where} differs from {lock.name} "
                                                f"(tools/workcell setup makes it equal):"))
        rows += [("", "", line) for line in d.lines()]
    else:
        extras = len(set(have) - set(required))
        rows.append(("OK", "Python packages", f"{where} is {lock.name} exactly ({len(required)} pins"
                                              + (f", plus {extras} of the optional lock)" if extras else ")")))
    return rows, ok


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--venv", type=Path, default=ROOT / ".venv", help="the environment to check (default: .venv/)")
    parser.add_argument("--requirements", type=Path, default=REQUIREMENTS)
    parser.add_argument("--lock", type=Path, default=LOCK)
    parser.add_argument("--optional-lock", type=Path, default=OPTIONAL_LOCK)
    parser.add_argument("--debian-list", type=Path, default=DEBIAN_LIST)
    parser.add_argument("--extras", action="store_true",
                        help="print only what setup uninstalls after installing the lock (uninstall_list)")
    args = parser.parse_args(argv)
    if args.extras:
        try:
            required = read_lock(args.lock)
            d = drift(required, installed(site_packages_of(args.venv)),
                      read_lock(args.optional_lock) if args.optional_lock.exists() else {})
        except LockError as e:
            print(f"error: {e}", file=sys.stderr)
            return 1
        print("\n".join(uninstall_list(d, required)))
        return 0
    rows, ok = report(args.venv, args.lock, args.optional_lock, args.debian_list, args.requirements)
    for status, what, detail in rows:
        print(f"{status:<5} {what:<16} {detail}" if status else f"{'':<22}  {detail}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
