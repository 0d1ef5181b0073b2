#!/usr/bin/env bash
# The size limits, run by the test command: no source file of nodes/*/src
# over 700 lines, no test file (tests/) over 1.5 times that. (Functions: at
# most 80 lines in nodes/*/src, by clippy's too_many_lines and clippy.toml.)
set -euo pipefail
cd "$(dirname "$0")/.."
status=0
over() {  # LIMIT FILE...
    local limit=$1
    shift
    for f in "$@"; do
        n=$(wc -l <"$f")
        if [ "$n" -gt "$limit" ]; then
            echo "size check: $f has $n lines, the limit is $limit: split it by what its parts do" >&2
            status=1
        fi
    done
}
mapfile -t sources < <(find nodes/*/src -name '*.rs' | sort)
mapfile -t tests < <(find tests -name '*.rs' | sort)
over 700 "${sources[@]}"
over 1050 "${tests[@]}"
[ "$status" -eq 0 ] && echo "sizes: ${#sources[@]} source files <= 700 lines, ${#tests[@]} test files <= 1050"
exit "$status"
