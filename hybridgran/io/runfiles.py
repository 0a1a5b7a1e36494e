"""Which files of an output folder a run wrote (:class:`RunFiles`), so that a run never mixes its
outputs with another's, nor deletes or overwrites a file it did not write.

The folder's manifest :data:`MANIFEST` names the command that owns the folder and lists every file
the run claimed, each before it was first written (a kill between the two leaves a listed file that
does not exist, never an unlisted one); a listed folder (a DEM engine's own) is the run's with all
it holds. A folder is taken when it holds none of the command's
products; a folder holding an earlier run of the same command only with ``resume`` (continue it) or
``overwrite`` (remove its listed files first); any product the manifest does not list is refused.
"""

import json
import shutil
from pathlib import Path

from hybridgran.errors import InputError
from hybridgran.io.files import output_folder, remove_temporaries, write_json

MANIFEST = "hybridgran-run.json"


class RunFiles:
    """The files one run has written into ``path`` (relative names), kept in its manifest."""

    def __init__(self, path, command, files=()):
        self.path = Path(path)
        self.command = command
        self.files = set(files)
        self._write()

    @classmethod
    def take(cls, path, command, products, *, resume=None, overwrite=False, legacy=None, what="--out"):
        """The folder ``path`` for a run of ``command`` (e.g. 'collapse') that writes ``products`` (file and
        folder names directly in it); InputError (one line) if it holds another run or foreign files.
        ``resume``: True to continue the run there, None for a command that cannot. ``legacy(path)``: whether
        a folder without a manifest holds a run of ``command`` from before manifests (its summary.json says
        so); its products then count as that run's."""
        path = output_folder(path, what)
        manifest = _read_manifest(path)
        if manifest is not None and manifest["command"] != command:
            raise InputError(
                f"{path}: holds the outputs of 'hybridgran {manifest['command']}', not of '{command}': "
                f"choose another {what}"
            )
        if manifest is None and legacy is not None and legacy(path):
            manifest = {"files": _foreign(path, products, set())}
        files = set(manifest["files"]) if manifest else set()
        foreign = _foreign(path, products, files)
        if foreign:  # checked before anything is removed: a refused run changes nothing
            raise InputError(
                f"{path}: holds {', '.join(foreign[:4])}{' ...' if len(foreign) > 4 else ''} that no "
                f"'{command}' run wrote there: choose another {what} (--overwrite removes only a run's own files)"
            )
        if resume or overwrite:  # the temporaries a killed run left
            remove_temporaries(path, *(path / name for name in products if (path / name).is_dir()))
        if overwrite:
            _remove(path, files)
            files = set()
        if _existing(path, files) and not (resume or overwrite):
            continues = "" if resume is None else "--resume continues it, "
            raise InputError(
                f"{path}: holds an earlier '{command}' run: {continues}--overwrite replaces it, "
                f"or choose another {what}"
            )
        return cls(path, command, files)

    def claim(self, name):
        """``path / name``, listed in the manifest before the caller writes it (a file, or a folder
        the run then owns with everything in it)."""
        name = Path(name).as_posix()
        if name not in self.files:
            self.files.add(name)
            self._write()
        return self.path / name

    def _write(self):
        write_json(self.path / MANIFEST, {"command": self.command, "files": sorted(self.files)})


def summary_of(*engines):
    """A ``legacy`` test for :meth:`RunFiles.take`: the folder's summary.json names one of ``engines``."""

    def written_by(path):
        try:
            return json.loads((path / "summary.json").read_text()).get("engine") in engines
        except (OSError, ValueError, AttributeError):
            return False

    return written_by


def _read_manifest(path):
    file = path / MANIFEST
    if not file.is_file():
        return None
    try:
        data = json.loads(file.read_text())
        ok = isinstance(data.get("command"), str) and all(isinstance(f, str) for f in data.get("files"))
    except (OSError, ValueError, AttributeError, TypeError):
        ok = False
    if not ok:
        raise InputError(f"{file}: not a run manifest (a JSON object with 'command' and 'files'): remove it by hand")
    return data


def _inside(path, name):
    """``path / name`` if it lies inside ``path`` (a manifest cannot point elsewhere), else None."""
    target = (path / name).resolve()
    return target if target.is_relative_to(path.resolve()) and target != path.resolve() else None


def _existing(path, files):
    return {name for name in files if (target := _inside(path, name)) is not None and target.exists()}


def _remove(path, files):
    """Delete the listed files and folders, then the folders they leave empty."""
    folders = set()
    for name in _existing(path, files):
        target = _inside(path, name)
        if target.is_dir():
            shutil.rmtree(target)
        else:
            target.unlink()
        folders.update(p for p in target.parents if p != path.resolve() and p.is_relative_to(path.resolve()))
    for folder in sorted(folders, key=lambda p: len(p.parts), reverse=True):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()


def _foreign(path, products, files):
    """The products present in ``path`` (files within product folders included) that ``files`` does not
    list; hidden files (a killed run's temporaries) aside."""
    found = []
    for name in products:
        target = path / name
        if target.is_dir():
            found += [p.relative_to(path).as_posix() for p in sorted(target.rglob("*")) if not p.is_dir()]
        elif target.exists():
            found.append(name)
    owned = [name for name in found if name in files or any(p.as_posix() in files for p in Path(name).parents)]
    return [name for name in found if name not in owned and not Path(name).name.startswith(".")]
