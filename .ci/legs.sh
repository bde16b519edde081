# The CI legs, shared by .ci/run (which installs each from its lock) and .ci/lock (which
# refreshes the locks). One line a leg: name, Python version, extras.
#   py311      every extra but ray: lint, layers, types, the whole suite, the CPU-path step
#   py311-ray  the ray extra (ray[rllib] pins an older gymnasium): the whole suite + Ray tests
#   py310      the oldest Python pyproject admits, no train extra (no PyTorch wheel here)
#   py312      newer Pythons, no train extra (no PyTorch wheel for them on these machines)
#   py313
#   docs       the docs extra only: the Sphinx API reference (docs/api/) built with -W
#   benchmarl  the benchmarl extra (BenchMARL 1.5 pins torchrl < 0.12: torchrl 0.11 here,
#              0.15 in py311): the BenchMARL tests and the native TorchRL env's tests
LEGS="py311:3.11:train,dev,integrations
py311-ray:3.11:train,dev,ray
py310:3.10:dev
py312:3.12:dev
py313:3.13:dev
docs:3.11:docs
benchmarl:3.11:benchmarl,dev"

# leg_python VERSION: the interpreter of that Python version, or nothing if absent
leg_python() {
  local v=$1 p
  for p in "python$v" /root/.pyenv/versions/"$v".*/bin/python /usr/bin/python"$v"; do
    if command -v "$p" >/dev/null 2>&1 && "$p" -c "import sys; assert sys.version.startswith('$v.')" 2>/dev/null; then
      command -v "$p"
      return 0
    fi
  done
  if [ "$(python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')" = "$v" ]; then
    command -v python3
  fi
}
