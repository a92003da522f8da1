#!/usr/bin/env bash
# Idempotent set-up for a fresh Debian/Ubuntu machine.
# Installs the Vulkan loader and Mesa's Vulkan software driver (lavapipe) only when no
# Vulkan driver is present; succeeds unchanged on a machine that already has one (e.g. a GPU).
set -euo pipefail

have_vulkan_driver() {
  # An ICD manifest is what the Vulkan loader looks for; any vendor's counts.
  local d
  for d in /usr/share/vulkan/icd.d /etc/vulkan/icd.d /usr/local/share/vulkan/icd.d; do
    if compgen -G "$d/*.json" > /dev/null; then return 0; fi
  done
  [ -n "${VK_ICD_FILENAMES:-}${VK_DRIVER_FILES:-}" ]
}

have_vulkan_loader() {
  ldconfig -p 2>/dev/null | grep -q 'libvulkan\.so\.1'
}

if have_vulkan_driver && have_vulkan_loader; then
  echo "setup: a Vulkan loader and driver are present; nothing to install"
else
  if ! command -v apt-get > /dev/null; then
    echo "setup: no Vulkan driver found and no apt-get to install Mesa's; install libvulkan1 and mesa-vulkan-drivers by hand" >&2
    exit 1
  fi
  SUDO=""
  if [ "$(id -u)" != 0 ]; then SUDO="sudo"; fi
  echo "setup: installing the Vulkan loader and Mesa's software driver (libvulkan1 mesa-vulkan-drivers)"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends libvulkan1 mesa-vulkan-drivers > /dev/null
  echo "setup: installed libvulkan1 mesa-vulkan-drivers"
fi

if ! command -v cargo > /dev/null; then
  echo "setup: cargo not found; install a Rust toolchain (rustup) first" >&2
  exit 1
fi
echo "setup: done"
