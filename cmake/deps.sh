#!/usr/bin/env bash
# Installs everything gyrofuse needs on Debian 12, idempotently.
#   1. Debian -dev packages via apt (skipped when all are present).
#   2. A headless VTK 9.1 (OSMesa, no X) with its OSMesa GLEW, built from Debian's
#      own source packages (apt-get source) into a versioned cache outside the checkout.
# Environment:
#   GYROFUSE_VTK_PREFIX  install prefix of the headless VTK
#                        (default /var/cache/gyrofuse/vtk-9.1.0-osmesa-r1)
#   GYROFUSE_JOBS        parallel build jobs (default: nproc)
set -euo pipefail

VTK_PREFIX="${GYROFUSE_VTK_PREFIX:-/var/cache/gyrofuse/vtk-9.1.0-osmesa-r1}"
JOBS="${GYROFUSE_JOBS:-$(nproc)}"
LOGS="$(dirname "$VTK_PREFIX")/logs"  # apt's and the VTK build's output, not the terminal's
log() { printf '[deps] %s\n' "$*"; }
# shellcheck source=cmake/progress.sh
. "$(dirname "$0")/progress.sh"

APT_PACKAGES=(
  build-essential cmake ninja-build pkg-config dpkg-dev git clang libclang-rt-14-dev
  libeigen3-dev libusb-1.0-0-dev libosmesa6-dev libfast-float-dev
  googletest libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev libfmt-dev nlohmann-json3-dev libtomlplusplus-dev libserialport-dev
  libssl-dev libpng-dev libzstd-dev
  umockdev libumockdev-dev
  chromium
  # a single-node Slurm for the nightly --scheduler slurm tests (tests/slurm_cluster.hpp)
  slurmctld slurmd slurm-client munge
  # xmllint: the JUnit XML tests validate against the Jenkins schema
  libxml2-utils
  # the Python module (app/python) for Debian's /usr/bin/python3, and its pytest suite
  pybind11-dev python3-dev python3-numpy python3-pytest
  # external libraries of the headless VTK build
  libutfcpp-dev zlib1g-dev libfreetype-dev libjpeg-dev libtiff-dev libexpat1-dev
  liblz4-dev liblzma-dev libdouble-conversion-dev
)

as_root() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

install_apt() {
  local missing=()
  for p in "${APT_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q 'install ok installed' || missing+=("$p")
  done
  if [ ${#missing[@]} -eq 0 ]; then
    log "apt packages: all ${#APT_PACKAGES[@]} present, skipping"
    return
  fi
  log "apt packages: installing ${#missing[@]} (log: $LOGS/apt.log)"
  as_root apt-get update -qq >"$LOGS/apt-update.log" 2>&1 || { tail -n 20 "$LOGS/apt-update.log" >&2; return 1; }
  # The tests start munged and Slurm themselves: the packages' own services must not start (nor
  # fail the install without a slurm.conf), so a policy-rc.d refuses them while apt runs.
  local policy=/usr/sbin/policy-rc.d ours=0
  if [ ! -e "$policy" ]; then
    printf '#!/bin/sh\nexit 101\n' | as_root tee "$policy" >/dev/null && as_root chmod 0755 "$policy" && ours=1
  fi
  local status=0
  run_logged "$LOGS/apt.log" "apt-get install" as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends "${missing[@]}" || status=$?
  if [ "$ours" -eq 1 ]; then as_root rm -f "$policy"; fi
  return "$status"
}

# Adds a deb-src twin of every configured Debian archive, reusing its URIs and suites
# so no host name is hard-coded here.
enable_source_index() {
  if apt-get indextargets 2>/dev/null | grep -q 'Created-By: Sources'; then
    return
  fi
  local out=/etc/apt/sources.list.d/gyrofuse-deb-src.sources
  if [ -f /etc/apt/sources.list.d/debian.sources ]; then
    sed -e 's/^Types:.*/Types: deb-src/' /etc/apt/sources.list.d/debian.sources | as_root tee "$out" >/dev/null
  elif [ -f /etc/apt/sources.list ]; then
    grep -E '^deb ' /etc/apt/sources.list | sed 's/^deb /deb-src /' |
      as_root tee /etc/apt/sources.list.d/gyrofuse-deb-src.list >/dev/null
  else
    log "no Debian archive configured in /etc/apt; cannot fetch source packages" >&2
    exit 1
  fi
  as_root apt-get update -qq >"$LOGS/apt-update.log" 2>&1
}

build_vtk() {
  if [ -f "$VTK_PREFIX/.gyrofuse-complete" ]; then
    log "headless VTK: found in $VTK_PREFIX, skipping"
    return
  fi
  enable_source_index
  log "fetching Debian's glew and vtk9 sources, building the OSMesa GLEW, configuring VTK"
  local work="${VTK_PREFIX}.build"
  mkdir -p "$work"
  cd "$work"

  if [ ! -d glew-src ]; then
    rm -rf glew-fetch && mkdir glew-fetch
    (cd glew-fetch && apt-get source -qq glew >>"$LOGS/sources.log" 2>&1) || { tail -n 20 "$LOGS/sources.log" >&2; exit 1; }
    mv "$(find glew-fetch -maxdepth 1 -mindepth 1 -type d -name 'glew-*' | head -n1)" glew-src
  fi
  mkdir -p "$VTK_PREFIX/lib" "$VTK_PREFIX/include"
  # -DGLEW_OSMESA makes glewInit query OSMesa instead of GLX; distinct soname so the
  # system's GLX-only libGLEW can never be picked up in its place.
  cc -O2 -fPIC -shared -DGLEW_OSMESA -DGLEW_NO_GLU -DGLEW_BUILD -Iglew-src/include \
    glew-src/src/glew.c -o "$VTK_PREFIX/lib/libGLEW_osmesa.so" \
    -Wl,-soname,libGLEW_osmesa.so -lOSMesa >"$LOGS/glew-build.log" 2>&1 || { tail -n 20 "$LOGS/glew-build.log" >&2; exit 1; }
  cp -r glew-src/include/GL "$VTK_PREFIX/include/"

  if [ ! -d vtk-src ]; then
    rm -rf vtk-fetch && mkdir vtk-fetch
    (cd vtk-fetch && apt-get source -qq vtk9 >>"$LOGS/sources.log" 2>&1) || { tail -n 20 "$LOGS/sources.log" >&2; exit 1; }
    mv "$(find vtk-fetch -maxdepth 1 -mindepth 1 -type d -name 'vtk9-*' | head -n1)" vtk-src
  fi

  local ext=()
  for m in glew utf8 zlib png freetype jpeg tiff expat lz4 lzma doubleconversion eigen; do
    ext+=("-DVTK_MODULE_USE_EXTERNAL_VTK_${m}=ON")
  done
  local groups=()
  for g in Imaging MPI Qt Rendering StandAlone Views Web; do
    groups+=("-DVTK_GROUP_ENABLE_${g}=DONT_WANT")
  done
  local mods=()
  for m in ChartsCore RenderingContextOpenGL2 RenderingOpenGL2 IOImage RenderingFreeType; do
    mods+=("-DVTK_MODULE_ENABLE_VTK_${m}=YES")
  done
  cmake -S vtk-src -B vtk-build -G Ninja \
    -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_INSTALL_PREFIX="$VTK_PREFIX" \
    -DCMAKE_INSTALL_RPATH='$ORIGIN' \
    -DBUILD_SHARED_LIBS=ON -DVTK_BUILD_TESTING=OFF -DVTK_BUILD_EXAMPLES=OFF \
    -DVTK_ENABLE_WRAPPING=OFF \
    -DVTK_OPENGL_HAS_OSMESA=ON -DVTK_USE_X=OFF -DVTK_DEFAULT_RENDER_WINDOW_OFFSCREEN=ON \
    "${groups[@]}" "${mods[@]}" \
    -DVTK_USE_EXTERNAL=OFF "${ext[@]}" \
    -DGLEW_INCLUDE_DIR="$VTK_PREFIX/include" \
    -DGLEW_LIBRARY="$VTK_PREFIX/lib/libGLEW_osmesa.so" \
    -DOSMESA_INCLUDE_DIR=/usr/include -DOSMESA_LIBRARY=/usr/lib/x86_64-linux-gnu/libOSMesa.so \
    >"$LOGS/vtk-configure.log" 2>&1 || { tail -n 60 "$LOGS/vtk-configure.log" >&2; exit 1; }
  log "building the headless VTK, about 20 min on 2 cores, once: it is cached in $VTK_PREFIX"
  run_logged "$LOGS/vtk-build.log" "VTK build" cmake --build vtk-build -j "$JOBS" || exit 1
  cmake --install vtk-build >"$LOGS/vtk-install.log" 2>&1 || { tail -n 20 "$LOGS/vtk-install.log" >&2; exit 1; }
  date -u +%FT%TZ > "$VTK_PREFIX/.gyrofuse-complete"
  cd /
  rm -rf "$work"
}

as_root mkdir -p "$LOGS"
install_apt
build_vtk
log "ready: VTK in $VTK_PREFIX"
