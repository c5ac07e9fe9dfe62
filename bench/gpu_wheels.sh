#!/usr/bin/env bash
# The wheels bench/gpu.sh installs on the device machine (its image has torch, JAX, numpy and
# pytest; nothing can be fetched there): grd-viz's own needs and the baselines', for its Python.
set -e
cd "$(dirname "$0")/.."
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo /.whl/ >> .git/info/exclude
pyver=${PYVER:-3.12}
for pkg in mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 gymnasium==1.4.0 glfw pyopengl \
           farama-notifications cloudpickle stable-baselines3 sbx-rl tfp-nightly decorator gast dm-tree; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version "$pyver" --implementation cp \
    --platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 \
    --platform manylinux2014_x86_64 --platform manylinux1_x86_64 --platform any -d .whl "$pkg"
done
du -sh .whl
