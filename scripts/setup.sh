#!/usr/bin/env bash
# Idempotent set-up shared by the README's two commands. Each step is skipped
# when already done:
#  - .deps/venv: Python with mujoco==3.17.0 (the MuJoCo library mujoco-rs
#    7.0.0 needs, and the reference simulator) and gymnasium-robotics==1.4.2
#    (the Fetch MJCF assets and the reference environments), and for the
#    tests (PQM_PROFILE=dev) their independent checkers: cyclonedds (a ROS 2
#    peer), yourdfpy (URDF), rosbags (rosbag2 bags);
#  - .deps/mujoco: libmujoco.so links to the wheel's libmujoco.so.3.17.0
#    (.cargo/config.toml points mujoco-rs there and sets the rpath);
#  - .deps/assets: the gymnasium-robotics asset folder (fetch/, stls/,
#    textures/ in their relative layout);
#  - EGL and Mesa's software OpenGL (apt, as root) for offscreen rendering;
#  - the release build of the `pqm` command.
set -euo pipefail
cd "$(dirname "$0")/.."

need() {
    command -v "$1" >/dev/null 2>&1 || {
        echo "setup: \`$1\` not found: $2" >&2
        exit 1
    }
}
need cargo "install the Rust toolchain (https://rustup.rs), then rerun"
need python3 "install Python 3 (used by the benchmark references)"
# DDS Security (the nodes' default `security` feature) links OpenSSL, and
# scripts/make_keystore.sh uses its command line.
if ! pkg-config --exists openssl 2>/dev/null || ! command -v openssl >/dev/null; then
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing OpenSSL (libssl-dev, openssl, pkg-config) for DDS Security"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q libssl-dev openssl pkg-config >/dev/null
    else
        echo "setup: OpenSSL's headers and command are needed for DDS Security (Debian: apt-get install libssl-dev openssl pkg-config), or build with --no-default-features on pqm_nodes" >&2
        exit 1
    fi
fi

# Offscreen rendering (`pqm render`, fetch_sim's camera, the rendering
# tests): MuJoCo draws through EGL, here Mesa's software rasteriser.
gl_missing() {
    local lib
    for lib in libEGL.so.1 libEGL_mesa.so.0 libGL.so.1; do
        ldconfig -p 2>/dev/null | grep -q "$lib" || return 0
    done
    return 1
}
if gl_missing; then
    gl_packages="libegl1 libegl-mesa0 libgl1-mesa-dri libgl1"
    if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
        echo "setup: installing EGL and Mesa ($gl_packages) for offscreen rendering"
        DEBIAN_FRONTEND=noninteractive apt-get install -y -q $gl_packages >/dev/null 2>&1 \
            || { apt-get update -q >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -q $gl_packages >/dev/null; }
    else
        echo "setup: offscreen rendering needs EGL and Mesa (Debian: apt-get install $gl_packages); without them \`pqm render\`, the camera and the rendering tests fail with a message naming them" >&2
    fi
fi

deps=.deps
venv="$deps/venv"
py="$venv/bin/python"
if ! "$py" -c 'import mujoco, gymnasium_robotics; assert mujoco.__version__ == "3.17.0"' 2>/dev/null; then
    echo "setup: installing mujoco 3.17.0 and gymnasium-robotics 1.4.2 into $venv"
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q --disable-pip-version-check "mujoco==3.17.0" "gymnasium-robotics==1.4.2"
fi
site=$("$py" -c 'import os, mujoco; print(os.path.dirname(mujoco.__file__))')
lib="$site/libmujoco.so.3.17.0"
[ -f "$lib" ] || { echo "setup: $lib not found in the mujoco wheel" >&2; exit 1; }
mkdir -p "$deps/mujoco"
ln -sfn "$(realpath "$lib")" "$deps/mujoco/libmujoco.so.3.17.0"
ln -sfn libmujoco.so.3.17.0 "$deps/mujoco/libmujoco.so"
# The tests' tools (the test command's set-up, PQM_PROFILE=dev, or
# PQM_TEST_TOOLS=1): the main job needs none of them.
test_tools="${PQM_TEST_TOOLS:-$([ "${PQM_PROFILE:-release}" = dev ] && echo 1 || echo 0)}"
# Eclipse Cyclone DDS, the foreign ROS 2 middleware of the interop tests.
if [ "$test_tools" = 1 ] && ! "$py" -c 'import cyclonedds' 2>/dev/null; then
    echo "setup: installing cyclonedds 11.0.1 (ROS 2 interop peer) into $venv"
    "$venv/bin/pip" install -q --disable-pip-version-check "cyclonedds==11.0.1"
fi
# The independent readers of the tests: yourdfpy (with trimesh) for the
# robot description, rosbags for the rosbag2 bags.
if [ "$test_tools" = 1 ] && ! "$py" -c 'import yourdfpy, trimesh, rosbags' 2>/dev/null; then
    echo "setup: installing yourdfpy 0.0.60 (URDF checker) and rosbags 0.11.9 (bag reader) into $venv"
    "$venv/bin/pip" install -q --disable-pip-version-check "yourdfpy==0.0.60" "rosbags==0.11.9"
fi
assets=$("$py" -c 'import os, gymnasium_robotics; print(os.path.join(os.path.dirname(gymnasium_robotics.__file__), "envs", "assets"))')
[ -f "$assets/fetch/push.xml" ] || { echo "setup: Fetch assets not found in $assets" >&2; exit 1; }
ln -sfn "$(realpath "$assets")" "$deps/assets"

profile="${PQM_PROFILE:-release}"
if [ "$profile" = release ]; then
    cargo build --release --locked -p pqm_cli -p pqm_nodes
else
    cargo build --locked -p pqm_cli -p pqm_nodes
fi
