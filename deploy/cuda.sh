#!/usr/bin/env bash
# The learner's CUDA build, made on a machine without a GPU or a system CUDA. `build` installs
# the CUDA 13.0 toolchain from PyPI wheels into .cuda/ (ignored by git; nothing system-wide),
# adds what the wheels lack for linking (unversioned .so links, a libcuda.so stub), builds
# `learner --features cuda` into target/cuda (so the CPU build in target/ is never touched), and
# lists the shared libraries the binary needs at run time with their sizes. The kernels are
# compiled for one compute capability (default 90, which candle's kernel builder makes sm_90a:
# H100 and H200 only); PTX from CUDA 13.0 loads on a driver of the 580 series or newer.
# `deploy/cuda.sh --help` lists the options.
set -euo pipefail

ROOT="$(cd "$(dirname "$0")/.." && pwd)"
CUDA_DIR="$ROOT/.cuda"
CUDA_HOME_DIR="$CUDA_DIR/nvidia/cu13" # the wheels' common root: bin/, include/, lib/, nvvm/
TARGET_DIR="$ROOT/target/cuda"

# CUDA 13.0 Update 2, the release the GPU machines' driver (580, CUDA 13.0) supports. nvcc
# needs crt, nvvm (cicc), cccl (<nv/target>, cub) and the runtime's headers; the learner links
# cudart, nvrtc, cublas (and cublasLt) and curand.
WHEELS=(
    nvidia-cuda-nvcc==13.0.88
    nvidia-cuda-crt==13.0.88
    nvidia-nvvm==13.0.88
    nvidia-cuda-cccl==13.0.85
    nvidia-cuda-runtime==13.0.96
    nvidia-cuda-nvrtc==13.0.88
    nvidia-cublas==13.0.2.14
    nvidia-curand==10.4.0.35
)
# The sonames the -l flags of cudarc and candle-kernels must find as lib<name>.so.
SONAMES=(libcudart.so.13 libnvrtc.so.13 libcublas.so.13 libcublasLt.so.13 libcurand.so.10)

usage() {
    cat <<'USAGE'
usage: deploy/cuda.sh COMMAND [options]

commands:
  build                   install the CUDA toolchain into .cuda/ (once), build
                          target/cuda/release/learner with --features cuda, list the
                          shared libraries it needs at run time

  check                   on a GPU machine (no Rust needed): the GPU bench with its
                          agreement with the CPU, the CPU learner's rate with 1, 2, 4, 8 and
                          14 gradient workers, the model's and learner's unit tests with
                          the GPU present, and a 3-minute deploy/run.sh --device cuda run;
                          a tree without build outputs unpacks target/cuda/bundle.tar.xz

build options:
  --compute-cap CC        the GPUs' compute capability without the dot (default 90)
  --jobs N                cargo's parallel jobs (default 1, niced, leaving the other cores)

check options:
  --seconds N             length of the training run (default 180)
  --libs DIR              where libcublas.so.13, libcublasLt.so.13 and libcurand.so.10 are
                          (default: .cuda/'s, else the first found under /usr/local/cuda*,
                          /usr/lib and Python's site-packages)

  -h, --help              this text
USAGE
}

die() {
    echo "cuda.sh: $*" >&2
    exit 2
}
need() { [[ $# -ge 2 && -n "$2" ]] || die "$1 needs a value (see --help)"; }
human() { awk -v b="$1" 'BEGIN { printf "%.1f MiB", b / 1048576 }'; }

# ---------------------------------------------------------------------------------------------
# The toolchain in .cuda/

# The pinned wheels, unpacked by pip into .cuda/; done again only when the list changes.
install_wheels() {
    local stamp="$CUDA_DIR/wheels.txt"
    if [[ -f "$stamp" ]] && diff -q <(printf '%s\n' "${WHEELS[@]}") "$stamp" >/dev/null; then
        echo "[cuda] toolchain already in $CUDA_DIR"
        return
    fi
    echo "[cuda] installing ${#WHEELS[@]} CUDA 13.0 wheels into $CUDA_DIR (about 600 MiB)"
    local start=$SECONDS
    rm -rf "$CUDA_DIR"
    mkdir -p "$CUDA_DIR"
    python3 -m pip install --quiet --disable-pip-version-check --no-warn-script-location \
        --root-user-action=ignore --no-deps --target "$CUDA_DIR" "${WHEELS[@]}" ||
        die "pip could not install the wheels"
    [[ -x "$CUDA_HOME_DIR/bin/nvcc" ]] || die "no nvcc in $CUDA_HOME_DIR/bin after the install"
    printf '%s\n' "${WHEELS[@]}" >"$stamp"
    echo "[cuda] installed in $((SECONDS - start)) s ($(du -sh "$CUDA_DIR" | cut -f1))"
}

# The wheels ship only versioned libraries (libcublas.so.13); `-lcublas` needs libcublas.so.
link_unversioned() {
    local so
    for so in "${SONAMES[@]}"; do
        [[ -f "$CUDA_HOME_DIR/lib/$so" ]] || die "no $so in $CUDA_HOME_DIR/lib"
        ln -sfn "$so" "$CUDA_HOME_DIR/lib/${so%.so.*}.so"
    done
}

# No wheel ships libcuda, which is the driver's, yet `-lcuda` must resolve at link time. As the
# CUDA toolkit does in lib64/stubs, this makes a stub with the driver's soname (so the binary
# records libcuda.so.1 and loads the GPU machine's real driver) and every driver entry point
# cudarc declares, each returning CUDA_ERROR_STUB_LIBRARY (34). It is named libcuda.so only, so
# the loader never picks it up at run time; cudarc searches lib/stubs under CUDA_HOME.
make_driver_stub() {
    local cudarc sys stubs src
    cudarc="$(cd "$ROOT" && cargo metadata --format-version 1 --features learner/cuda |
        python3 -c 'import json, sys
packages = json.load(sys.stdin)["packages"]
print(next(p["manifest_path"] for p in packages if p["name"] == "cudarc"))')" ||
        die "cargo metadata found no cudarc"
    sys="$(dirname "$cudarc")/src/driver/sys/mod.rs"
    [[ -f "$sys" ]] || die "no driver bindings at $sys"
    stubs="$CUDA_HOME_DIR/lib/stubs"
    src="$stubs/libcuda.c"
    mkdir -p "$stubs"
    {
        echo "/* Link-time stub of libcuda.so.1, made by deploy/cuda.sh from" \
            "$(basename "$(dirname "$cudarc")"). */"
        sed -nE 's/^[[:space:]]+fn (cu[A-Za-z0-9_]+)\(.*/\1/p' "$sys" | sort -u |
            awk '{ print "int " $1 "(void) { return 34; }" }'
    } >"$src.new"
    if [[ -f "$stubs/libcuda.so" ]] && cmp -s "$src.new" "$src"; then
        rm "$src.new"
        return
    fi
    mv "$src.new" "$src"
    cc -shared -fPIC -O0 -Wl,-soname,libcuda.so.1 -o "$stubs/libcuda.so" "$src" ||
        die "could not compile the libcuda stub"
    echo "[cuda] libcuda stub: $(grep -c '^int ' "$src") driver entry points"
}

# What the build scripts of cudarc and candle-kernels (cudaforge) read.
export_toolchain_env() {
    local cc="$1"
    export CUDA_HOME="$CUDA_HOME_DIR"     # cudarc: link search roots (lib, lib/stubs)
    export NVCC="$CUDA_HOME_DIR/bin/nvcc" # cudaforge: which nvcc compiles the kernels
    export PATH="$CUDA_HOME_DIR/bin:$PATH"
    export CUDARC_CUDA_VERSION=13000 # cudarc: the bindings' CUDA version, not parsed from nvcc
    export CUDA_COMPUTE_CAP="$cc"    # cudaforge: the target arch; there is no nvidia-smi here
    export CUDAFORGE_THREADS=1       # cudaforge: one nvcc at a time (its default: every core)
    export CARGO_TARGET_DIR="$TARGET_DIR"
}

# The binary's NEEDED libraries, and theirs within .cuda/: where each comes from and its size.
list_runtime_libs() {
    local bin="$1" lib path total=0 seen=" "
    local -a queue
    mapfile -t queue < <(readelf -d "$bin" | sed -nE 's/.*\(NEEDED\).*\[(.*)\]/\1/p')
    echo "[cuda] shared libraries it needs at run time:"
    while [[ ${#queue[@]} -gt 0 ]]; do
        lib="${queue[0]}"
        queue=("${queue[@]:1}")
        [[ "$seen" == *" $lib "* ]] && continue
        seen+="$lib "
        path="$CUDA_HOME_DIR/lib/$lib"
        if [[ "$lib" == libcuda.so.1 ]]; then
            printf '  %-24s the GPU machine'"'"'s driver\n' "$lib"
        elif [[ -f "$path" ]]; then
            local size
            size=$(stat -c %s "$path")
            total=$((total + size))
            printf '  %-24s %10s  %s\n' "$lib" "$(human "$size")" "$path"
            mapfile -t -O "${#queue[@]}" queue < <(readelf -d "$path" |
                sed -nE 's/.*\(NEEDED\).*\[(.*)\]/\1/p')
        else
            printf '  %-24s the system\n' "$lib"
        fi
    done
    # libnvrtc opens its builtins with dlopen, so they are in no NEEDED list.
    if [[ "$seen" == *" libnvrtc.so.13 "* ]]; then
        path=$(ls "$CUDA_HOME_DIR"/lib/libnvrtc-builtins.so.13.* 2>/dev/null | head -n 1)
        if [[ -n "$path" ]]; then
            total=$((total + $(stat -c %s "$path")))
            printf '  %-24s %10s  %s (dlopened by libnvrtc)\n' "$(basename "$path")" \
                "$(human "$(stat -c %s "$path")")" "$path"
        fi
    fi
    echo "[cuda] CUDA libraries to put beside it (LD_LIBRARY_PATH): $(human "$total") in all"
    echo "[cuda] newest glibc symbol it needs: $(objdump -T "$bin" | grep -o 'GLIBC_[0-9.]*' |
        sort -uV | tail -n 1)"
}

# ---------------------------------------------------------------------------------------------
# Commands

cmd_build() {
    local cc=90 jobs=1
    while [[ $# -gt 0 ]]; do
        case "$1" in
        --compute-cap) need "$@"; cc="$2"; shift 2 ;;
        --jobs) need "$@"; jobs="$2"; shift 2 ;;
        -h | --help) usage; exit 0 ;;
        *) die "unknown build option \`$1\` (see --help)" ;;
        esac
    done
    [[ "$cc" =~ ^[1-9][0-9]{1,2}[af]?$ ]] ||
        die "--compute-cap takes a capability without the dot such as 90, not \`$cc\`"
    [[ "$jobs" =~ ^[1-9][0-9]{0,2}$ ]] || die "--jobs takes a whole number, not \`$jobs\`"
    command -v python3 >/dev/null || die "python3 (with pip) is needed to install the wheels"

    install_wheels
    link_unversioned
    make_driver_stub
    export_toolchain_env "$cc"

    echo "[cuda] building learner --features cuda for sm_$cc into $TARGET_DIR"
    local start=$SECONDS
    (cd "$ROOT" && nice -n 19 cargo build --release -p learner --features cuda -j "$jobs") ||
        die "the build failed"
    # The unit tests of model and learner, built with the GPU path, for `check` to run where
    # there is a GPU; their executables are listed, relative to the repository (a GPU machine's
    # copy of it may live elsewhere), in target/cuda/gpu-tests.txt.
    (cd "$ROOT" && nice -n 19 cargo test --release -p model -p learner --lib -j "$jobs" \
        --features model/cuda,learner/cuda --no-run --message-format json) |
        python3 -c 'import json, os, sys
for line in sys.stdin:
    m = json.loads(line)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["profile"]["test"]:
        print(os.path.relpath(m["executable"], sys.argv[1]))' "$ROOT" \
        >"$TARGET_DIR/gpu-tests.txt" || die "the test build failed"
    local bin="$TARGET_DIR/release/learner"
    [[ -x "$bin" ]] || die "the build left no $bin"
    echo "[cuda] built in $((SECONDS - start)) s: $bin ($(human "$(stat -c %s "$bin")"))"
    # The release profile keeps line tables; a copy to carry elsewhere can do without them.
    local stripped
    stripped="$(mktemp)"
    strip -o "$stripped" "$bin" && echo "[cuda] stripped of its debug info" \
        "(strip -o OUT learner): $(human "$(stat -c %s "$stripped")")"
    rm -f "$stripped"
    list_runtime_libs "$bin"
    pack_bundle
}

# What `check` needs on a GPU machine, whose copy of the tree travels without build outputs and
# at most 64 MiB in all: the CUDA learner, the CPU actor, storage daemon and supervisor (for
# its training run) and the GPU unit tests, stripped and packed with xz into
# target/cuda/bundle.tar.xz, at the paths they have here. The CUDA libraries do not travel
# (about 690 MiB): `check` finds them on that machine.
pack_bundle() {
    local stage exe bundle="$TARGET_DIR/bundle.tar.xz"
    nice -n 19 "$ROOT/deploy/build.sh" cuda || die "the build of the CPU binaries failed"
    stage="$(mktemp -d)"
    mkdir -p "$stage/target/cuda/release" "$stage/target/release"
    strip -o "$stage/target/cuda/release/learner" "$TARGET_DIR/release/learner"
    for exe in actor storage-daemon supervisor; do
        strip -o "$stage/target/release/$exe" "$ROOT/target/release/$exe"
    done
    cp "$TARGET_DIR/gpu-tests.txt" "$stage/target/cuda/gpu-tests.txt"
    while read -r exe; do
        mkdir -p "$stage/$(dirname "$exe")"
        strip -o "$stage/$exe" "$ROOT/$exe"
    done <"$TARGET_DIR/gpu-tests.txt"
    tar -C "$stage" -cf - . | xz -6 -T0 >"$bundle.new" || die "could not pack $bundle"
    mv "$bundle.new" "$bundle"
    rm -rf "$stage"
    echo "[cuda] for a GPU machine: $bundle ($(human "$(stat -c %s "$bundle")")); carry it with" \
        "the tree, and check unpacks it"
}

# A tree without the binaries (a GPU machine's copy) takes them from the bundle `build` packed;
# Python's tarfile unpacks it, so the machine needs neither Rust nor xz.
unpack_bundle() {
    local bundle="$TARGET_DIR/bundle.tar.xz"
    [[ -x "$TARGET_DIR/release/learner" ]] && return
    [[ -f "$bundle" ]] ||
        die "no $TARGET_DIR/release/learner and no $bundle: run deploy/cuda.sh build on the build machine"
    echo "[cuda] unpacking $bundle"
    python3 -c 'import sys, tarfile
with tarfile.open(sys.argv[1]) as t:
    try:
        t.extractall(sys.argv[2], filter="tar")
    except TypeError:  # a Python from before extraction filters
        t.extractall(sys.argv[2])' "$bundle" "$ROOT" || die "could not unpack $bundle"
}

# The directory holding libcublasLt.so.13 (and its siblings) on this machine, or nothing.
find_libs() {
    local dir
    for dir in "$CUDA_HOME_DIR/lib" /usr/local/cuda*/lib64 /usr/local/cuda*/targets/*/lib \
        /usr/lib/x86_64-linux-gnu $(python3 -c 'import site; print(" ".join(site.getsitepackages()))' \
        2>/dev/null | sed 's|\([^ ]*\)|\1/nvidia/cu13/lib|g'); do
        if [[ -f "$dir/libcublasLt.so.13" && -f "$dir/libcurand.so.10" ]]; then
            echo "$dir"
            return
        fi
    done
}

cmd_check() {
    local secs=180 libs=""
    while [[ $# -gt 0 ]]; do
        case "$1" in
        --seconds) need "$@"; secs="$2"; shift 2 ;;
        --libs) need "$@"; libs="$2"; shift 2 ;;
        -h | --help) usage; exit 0 ;;
        *) die "unknown check option \`$1\` (see --help)" ;;
        esac
    done
    [[ "$secs" =~ ^[1-9][0-9]{0,4}$ ]] || die "--seconds takes a whole number, not \`$secs\`"
    local learner="$TARGET_DIR/release/learner" bin_dir
    unpack_bundle
    for b in actor storage-daemon supervisor; do
        [[ -x "$ROOT/target/release/$b" ]] ||
            die "no target/release/$b: build it with cargo build --release -p actor -p storage-daemon -p deploy"
    done
    command -v nvidia-smi >/dev/null ||
        die "no NVIDIA driver here (no nvidia-smi): check runs on a GPU machine"
    nvidia-smi -L
    libs="${libs:-$(find_libs)}"
    [[ -n "$libs" && -f "$libs/libcublasLt.so.13" ]] ||
        die "no CUDA 13 libcublasLt.so.13 / libcurand.so.10 here: pass --libs DIR"
    export LD_LIBRARY_PATH="$libs${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
    echo "[cuda] CUDA libraries from $libs"

    echo "[cuda] 1/4 learner bench on the GPU"
    "$learner" bench --device cuda --threads 1 --reps 20 || die "the GPU bench failed"

    echo "[cuda] 2/4 the CPU learner's gradient workers on this machine's $(nproc) cores"
    local counts=1 k
    for k in 2 4 8 14; do ((k <= $(nproc))) && counts+=",$k"; done
    "$learner" bench --gradient-workers "$counts" --rounds 2 --reps 5 ||
        die "the gradient-worker bench failed"

    echo "[cuda] 3/4 the unit tests of model and learner, GPU present"
    [[ -s "$TARGET_DIR/gpu-tests.txt" ]] || die "no $TARGET_DIR/gpu-tests.txt: run build again"
    local exe failed=0 out
    out="$(mktemp)"
    while read -r exe; do
        # Once each; --nocapture shows a GPU test's skip line, if it skips.
        "$ROOT/$exe" --test-threads 1 --nocapture >"$out" 2>&1 || failed=1
        grep -E "skipped|ran on the CPU only|test result|FAILED|panicked" "$out" || true
    done <"$TARGET_DIR/gpu-tests.txt"
    rm -f "$out"
    [[ "$failed" -eq 0 ]] || die "a unit test failed on the GPU machine"

    echo "[cuda] 4/4 a ${secs}-second training run on the GPU, actors on the CPU's cores"
    bin_dir="$(mktemp -d)"
    ln -s "$learner" "$bin_dir/learner"
    ln -s "$ROOT/target/release/actor" "$bin_dir/actor"
    ln -s "$ROOT/target/release/storage-daemon" "$bin_dir/storage-daemon"
    ln -s "$ROOT/target/release/supervisor" "$bin_dir/supervisor"
    local run="$bin_dir/run" actors=$(($(nproc) > 3 ? $(nproc) - 2 : 1))
    "$ROOT/deploy/run.sh" --device cuda --bin-dir "$bin_dir" --actors "$actors" --updates 0 \
        --wall-clock "${secs}s" --run-dir "$run" --eval-episodes 20 >"$bin_dir/log" 2>&1 ||
        die "the training run failed (log: $bin_dir/log)"
    # learner.csv's columns by their header names; the rows after the first 20 s.
    awk -F, -v actors="$actors" 'NR == 1 { for (i = 1; i <= NF; i++) c[$i] = i; next }
        NR == 2 { t0 = $1 }
        $1 - t0 >= 20 && $c["episodes_per_s"] > 0 {
            n++; u += $c["episodes_per_s"]; l += $c["policy_lag_mean"]; last = $c["updates"] }
        END { if (n) printf "[cuda] %d actors: %.1f updates/s, policy lag %.1f (means of %d rows); %d updates\n",
              actors, u / n, l / n, n, last; else print "[cuda] no learner.csv rows after 20 s" }' \
        "$run/learner.csv"
}

[[ $# -ge 1 ]] || {
    usage >&2
    exit 2
}
case "$1" in
build) shift; cmd_build "$@" ;;
check) shift; cmd_check "$@" ;;
-h | --help) usage ;;
*) die "unknown command \`$1\` (see --help)" ;;
esac
