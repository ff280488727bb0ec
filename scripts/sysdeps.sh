#!/usr/bin/env bash
# System packages the firmware build and its tests need: clang with libFuzzer and
# the sanitizer runtimes, and the Cortex-M cross compiler. Installed with apt-get
# when missing (CI and fresh machines run as root); otherwise says what to install.
set -euo pipefail
need=()
command -v gcc >/dev/null || need+=(gcc)
command -v clang >/dev/null || need+=(clang)
ls /usr/lib/llvm-*/lib/clang/*/lib/linux/libclang_rt.fuzzer-x86_64.a >/dev/null 2>&1 || need+=(libclang-rt-14-dev)
command -v arm-none-eabi-gcc >/dev/null || need+=(gcc-arm-none-eabi)
[ -d /usr/lib/arm-none-eabi/newlib ] || need+=(libnewlib-arm-none-eabi)
[ ${#need[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
  echo "sysdeps: apt-get install ${need[*]}" >&2
  apt-get update -qq >/dev/null 2>&1 || echo "sysdeps: apt-get update failed; trying the package lists as they are" >&2
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
else
  echo "sysdeps: missing ${need[*]}; install them (Debian: sudo apt-get install ${need[*]})" >&2
  exit 1
fi
