#!/usr/bin/env bash
# Download the wheels the GPU machine lacks (its image has Python 3.12, jax 0.11 with CUDA, flax,
# optax, orbax, numpy, safetensors, matplotlib, tqdm, pyyaml) into <repo>/.whl, which the device
# tool carries. Run here, once, before the device call.
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
grep -qx '/.whl/' .git/info/exclude 2>/dev/null || echo '/.whl/' >> .git/info/exclude
mkdir -p .whl
plat=(--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64
      --platform manylinux2014_x86_64 --platform manylinux1_x86_64 --platform any)
for w in mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-studio-wasm==4.0.1 mujoco-mjx==3.17.0 brax==0.14.2 ml-collections==1.1.0 \
         jaxopt==0.8.5 tensorboardx==2.6.5 trimesh==5.2.4 flask==3.1.3 flask-cors==6.0.5 \
         itsdangerous==2.2.0 blinker==1.9.0 glfw==2.11.1 pyopengl==3.1.10; do
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp \
    "${plat[@]}" -d .whl "$w"
done
du -sh .whl && ls .whl
