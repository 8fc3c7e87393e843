# Sourced by scripts/fly and scripts/test: installs the Debian packages Canopy needs.
# Why each one is here is in README.md ("Dependencies"). Runs apt-get only when something is
# missing, and then `apt-get update` first.
CANOPY_PACKAGES=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libsimbody-dev libgtest-dev libgmock-dev libbenchmark-dev
  libncurses-dev nlohmann-json3-dev
  can-utils user-mode-linux iproute2 kmod
  gcc-arm-none-eabi libnewlib-arm-none-eabi libstdc++-arm-none-eabi-newlib binutils-arm-none-eabi
  g++-aarch64-linux-gnu qemu-system-arm qemu-user-static
  python3 python3-torch python3-numpy
  valgrind tmux slurm-wlm munge
  python3-matplotlib
  nodejs dpkg-dev
  clang libclang-rt-14-dev
)

canopy_install_deps() {
  local missing=()
  local p
  for p in "${CANOPY_PACKAGES[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
  done
  # Debian's npm is its own package; a nodejs from elsewhere may bundle npm and conflict with it.
  command -v npm >/dev/null || missing+=(npm)
  if [ ${#missing[@]} -eq 0 ]; then
    return 0
  fi
  echo "canopy: installing Debian packages: ${missing[*]}"
  local sudo=""
  [ "$(id -u)" -eq 0 ] || sudo="sudo"
  $sudo apt-get update
  DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y --no-install-recommends "${missing[@]}"
}
