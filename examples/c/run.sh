#!/usr/bin/env bash
# Build the C ABI (crates/tme-capi), compile examples/c/predict_and_control.c under
# AddressSanitizer and UndefinedBehaviorSanitizer against include/tme.h and the static
# library, run it on a model written by the Python package, and compare every number it
# prints with tme.Predictor and tme.control.Controller (compare.py: bit for bit). Also
# links the same program against the shared library, and a C++ file against the header.
#
#   bash examples/c/run.sh        (the venv with `pip install ".[test]"` active)
#
# Exits non-zero on a build error, a sanitizer report, or any mismatch.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
cd "$root"

CC="${CC:-cc}"
CXX="${CXX:-c++}"
PYTHON="${PYTHON:-python}"

work="$(mktemp -d "${TMPDIR:-/tmp}/tme-c-example.XXXXXX")"
trap 'rm -rf "$work"' EXIT

echo "== cargo build --release -p tme-capi"
cargo build --release -p tme-capi
target_dir="$(cargo metadata --format-version 1 --no-deps |
    "$PYTHON" -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"
lib_dir="$target_dir/release"
include_dir="$root/crates/tme-capi/include"
# What `cargo rustc -p tme-capi --release --crate-type staticlib -- --print
# native-static-libs` prints on Linux (glibc): the system libraries Rust's std needs.
native_libs=(-lgcc_s -lutil -lrt -lpthread -lm -ldl -lc)

# -fno-sanitize-recover: a UBSan report stops the program with a non-zero status, as an
# ASan report does.
cflags=(-std=c11 -O1 -g -fsanitize=address,undefined -fno-omit-frame-pointer
    -fno-sanitize-recover=all -Wall -Wextra -Werror -I "$include_dir")

echo "== $CC ${cflags[*]} predict_and_control.c libtme_capi.a"
"$CC" "${cflags[@]}" "$here/predict_and_control.c" "$lib_dir/libtme_capi.a" \
    "${native_libs[@]}" -o "$work/predict_and_control_static"
echo "== $CC ... predict_and_control.c -ltme_capi (shared)"
"$CC" "${cflags[@]}" "$here/predict_and_control.c" -L "$lib_dir" -ltme_capi \
    -Wl,-rpath,"$lib_dir" -o "$work/predict_and_control_shared"

echo "== $CXX: the header in a C++ program, linked against the static library"
cat > "$work/smoke.cpp" <<'CPP'
#include <cstdio>
#include "tme.h"
int main() {
    TmePredictor *p = nullptr;
    const int32_t rc = tme_predictor_load("/nonexistent/model.tme", &p);
    std::printf("tme %s from C++: load of a missing file -> %d (%s)\n", tme_version(), rc,
                tme_last_error_message());
    return (rc == TME_E_IO && p == nullptr) ? 0 : 1;
}
CPP
"$CXX" -std=c++11 -O1 -g -fsanitize=address,undefined -fno-omit-frame-pointer \
    -fno-sanitize-recover=all -Wall -Wextra -Werror -I "$include_dir" "$work/smoke.cpp" \
    "$lib_dir/libtme_capi.a" "${native_libs[@]}" -o "$work/smoke_cpp"
"$work/smoke_cpp"

echo "== the model, inputs and configuration, written by the Python package"
"$PYTHON" "$here/make_model.py" "$work"

export ASAN_OPTIONS="detect_leaks=1:halt_on_error=1:abort_on_error=0:exitcode=23"
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:exitcode=24"
for kind in static shared; do
    echo "== predict_and_control ($kind library)"
    "$work/predict_and_control_$kind" "$work/model.tme" "$work/inputs.txt" \
        "$work/control.json" > "$work/out_$kind.txt" 2> "$work/err_$kind.txt" || {
        status=$?
        cat "$work/err_$kind.txt" >&2
        echo "run.sh: predict_and_control ($kind) exited with status $status" >&2
        exit 1
    }
    # Expected messages (the NaN and inf rows) only; any sanitizer text is a failure.
    if grep -E "Sanitizer|runtime error" "$work/err_$kind.txt" >&2; then
        echo "run.sh: a sanitizer report ($kind)" >&2
        exit 1
    fi
done
head -n 4 "$work/out_static.txt"
echo "..."
sed -n '/^step/p' "$work/out_static.txt" | head -n 3
echo "stderr of the run (the expected errors):"
cat "$work/err_static.txt"
if ! cmp -s "$work/out_static.txt" "$work/out_shared.txt"; then
    echo "run.sh: the static and the shared build print different output" >&2
    diff "$work/out_static.txt" "$work/out_shared.txt" >&2 || true
    exit 1
fi
# Reading from stdin gives the same output.
"$work/predict_and_control_static" "$work/model.tme" - "$work/control.json" \
    < "$work/inputs.txt" 2> /dev/null | cmp -s - "$work/out_static.txt" || {
    echo "run.sh: reading the inputs from stdin gives different output" >&2
    exit 1
}

echo "== compare with tme.Predictor and tme.control.Controller"
"$PYTHON" "$here/compare.py" "$work/model.tme" "$work/inputs.txt" "$work/control.json" \
    "$work/out_static.txt"
echo "run.sh: OK"
