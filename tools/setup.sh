#!/usr/bin/env bash
# Idempotent set-up for dolfdens on Debian 12 (dolfinx 0.5.2) or Debian 13 (dolfinx 0.9).
#
#  1. installs the Debian packages the project needs, only when one is missing
#     (apt-get update first, and only then);
#  2. creates .venv from the system Python with --system-site-packages, so that dolfinx,
#     PETSc, MPI, gmsh, ... are Debian's;
#  3. pip-installs dolfdens in editable mode with its test extra (what Debian lacks), and pyvista
#     with its VTK wheel (the renderer) pinned to Debian's numpy, matplotlib and pillow, so that pip
#     never brings second copies of them; again only when pyproject.toml or this script changed
#     since the last install.
#
# `tools/setup.sh --test` (what `make test` runs) also installs Debian's ParaView, which the suite
# uses to check that ParaView reads the XDMF files a run writes.
#
# When everything is in place it takes well under a second and changes nothing.
set -euo pipefail
cd "$(dirname "$0")/.."

packages=(python3-dolfinx python3-petsc4py python3-mpi4py python3-gmsh python3-meshio
          python3-h5py python3-skimage python3-scipy python3-matplotlib python3-pil python3-slepc4py python3-venv
          openmpi-bin
          # off-screen rendering for pyvista/VTK without a display: Mesa's EGL and its software driver
          libegl1 libegl-mesa0 libgl1-mesa-dri)
case "${1:-}" in
  --test) packages+=(paraview python3-paraview) ;;
  "") ;;
  *) echo "setup: unknown option ${1} (use: tools/setup.sh [--test])" >&2; exit 2 ;;
esac
say() { echo "setup: $*"; }

missing=()
for p in "${packages[@]}"; do
  status=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  [ "$status" = "install ok installed" ] || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then sudo=(); elif command -v sudo >/dev/null; then sudo=(sudo); else
    echo "setup: missing Debian packages: ${missing[*]}" >&2
    echo "setup: run as root: apt-get update && apt-get install -y ${missing[*]}" >&2
    exit 1
  fi
  say "installing Debian packages: ${missing[*]}"
  "${sudo[@]}" apt-get update -qq
  DEBIAN_FRONTEND=noninteractive "${sudo[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

if [ ! -x .venv/bin/python ]; then
  say "creating .venv from /usr/bin/python3 (--system-site-packages)"
  /usr/bin/python3 -m venv --system-site-packages .venv
fi

stamp=.venv/.dolfdens-installed
want=$(cat pyproject.toml tools/setup.sh | sha256sum | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || [ ! -x .venv/bin/dolfdens ]; then
  say "pip install -e '.[test]' into .venv"
  .venv/bin/python -m pip install -q --disable-pip-version-check -e '.[test]'
  # what pyvista needs that Debian already provides, pinned to Debian's versions
  constraints=.venv/debian-constraints.txt
  .venv/bin/python -c '
import importlib.metadata as metadata
for name in ("numpy", "matplotlib", "pillow", "scipy", "meshio", "packaging", "pyyaml"):
    try:
        print(f"{name}=={metadata.version(name)}")
    except metadata.PackageNotFoundError:
        pass' > "$constraints"
  say "pip install pyvista (with its VTK wheel) into .venv, keeping Debian's numpy, matplotlib, pillow"
  if ! .venv/bin/python -m pip install -q --disable-pip-version-check -c "$constraints" -e '.[render]'; then
    say "warning: pyvista could not be installed: run snapshots fall back to matplotlib, dolfdens render is unavailable"
  fi
  echo "$want" > "$stamp"
fi
say "ready ($(.venv/bin/python -c 'import dolfinx; print("dolfinx", dolfinx.__version__)'), Debian $(cat /etc/debian_version))"
