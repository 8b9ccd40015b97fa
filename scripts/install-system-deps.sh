#!/usr/bin/env bash
# Installs the Debian packages the build needs, when it can; otherwise says
# exactly what to install. Cheap when everything is there already.
set -euo pipefail

packages=()
need_pkg() { dpkg-query -W -f='${Status}' "$1" 2>/dev/null | grep -q "install ok installed" || packages+=("$1"); }
need_cmd() { command -v "$1" >/dev/null 2>&1 || packages+=("$2"); }

need_pkg libbox2d-dev      # the physics (Box2D 2.4)
need_pkg libgtest-dev      # the C++ tests
need_pkg libssl-dev        # HMAC-SHA256 of the authentication trailer (OpenSSL's libcrypto)
need_pkg libglib2.0-0      # liblcm needs glib at run time
need_cmd cmake cmake
need_cmd g++ g++
need_cmd make make
need_cmd ip iproute2       # private network namespaces for the tests
need_cmd javac default-jdk-headless  # Java message classes for lcm-spy
need_pkg default-jre       # lcm-spy is a Swing window: a JRE with AWT, not only the headless one
need_cmd Xvfb xvfb         # the lcm-spy test runs it on a virtual display

if [ ${#packages[@]} -eq 0 ]; then
  exit 0
fi

if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
  echo "installing system packages: ${packages[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${packages[@]}"
else
  echo "error: missing system packages: ${packages[*]}" >&2
  echo "install them with:  sudo apt-get install ${packages[*]}" >&2
  exit 1
fi
