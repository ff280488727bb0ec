#!/usr/bin/env bash
# System packages the firmware build and its tests need: clang with libFuzzer and
# the sanitizer runtimes, the Cortex-M cross compiler, QEMU and cppcheck. Installed
# with apt-get when missing (CI and fresh machines run as root); otherwise says what
# to install.
set -euo pipefail
need=()
command -v gcc >/dev/null || need+=(gcc)
command -v clang >/dev/null || need+=(clang)
ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1 || need+=(libclang-rt-14-dev)
command -v arm-none-eabi-gcc >/dev/null || need+=(gcc-arm-none-eabi)
[ -d /usr/lib/arm-none-eabi/newlib ] || need+=(libnewlib-arm-none-eabi)
# The emulated Cortex-M4 run of the firmware (QEMU) and its static analysis: installed
# like the rest; where they cannot be, their tests skip and say so.
opt=()
command -v qemu-system-arm >/dev/null || opt+=(qemu-system-arm)
command -v cppcheck >/dev/null || opt+=(cppcheck)
[ ${#need[@]} -eq 0 ] && [ ${#opt[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "sysdeps: apt-get install ${need[*]} ${opt[*]}" >&2
  apt-get update -qq >/dev/null 2>&1 || echo "sysdeps: apt-get update failed; trying the package lists as they are" >&2
  if [ ${#need[@]} -gt 0 ]; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
  fi
  if [ ${#opt[@]} -gt 0 ]; then
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${opt[@]}" >/dev/null \
      || echo "sysdeps: could not install ${opt[*]}: the emulated Cortex-M4 run / cppcheck will skip" >&2
  fi
elif [ ${#need[@]} -gt 0 ]; then
  echo "sysdeps: missing ${need[*]}; install them (Debian: sudo apt-get install ${need[*]} ${opt[*]})" >&2
  exit 1
else
  echo "sysdeps: not installed: ${opt[*]} (Debian: sudo apt-get install ${opt[*]}); their tests skip" >&2
fi
