#!/usr/bin/env bash
# Render check of a uavflow report page in headless Chromium (Debian's `chromium` package).
#
#   tools/check_html.sh DIR_OR_INDEX_HTML [SCREENSHOT.png]
#
# Checks, for the page and (given a run directory) every suite page it links:
#   1. no external URL (http:// or https://) in the page: it must open offline;
#   2. every local href/src target exists;
#   3. headless Chromium renders the page without network access to a screenshot PNG that is
#      not blank (at least 20 kB; a white 1280x2000 page compresses to a few kB).
# Exit 0 when all pass, 1 when a check fails, 2 on bad arguments. Without chromium the render
# step is skipped with a note (set REQUIRE_CHROMIUM=1 to make that a failure).
set -u
target="${1:-}"
shot="${2:-}"
if [ -z "$target" ]; then
  echo "usage: $0 DIR_OR_INDEX_HTML [SCREENSHOT.png]" >&2
  exit 2
fi
if [ -d "$target" ]; then target="$target/index.html"; fi
if [ ! -f "$target" ]; then
  echo "check_html: $target: no such file" >&2
  exit 2
fi

fail=0
pages=("$target")
top_dir=$(dirname "$target")
# A run directory's index links suite pages: check them too.
while IFS= read -r sub; do
  [ -n "$sub" ] && [ -f "$top_dir/$sub" ] && pages+=("$top_dir/$sub")
done < <(grep -o 'href="[^"#]*/index.html"' "$target" | sed 's/^href="//; s/"$//')

for page in "${pages[@]}"; do
  dir=$(dirname "$page")
  if grep -qE 'https?://' "$page"; then
    echo "check_html: $page: external URL found:" >&2
    grep -oE 'https?://[^" ]*' "$page" | head -5 >&2
    fail=1
  fi
  while IFS= read -r link; do
    case "$link" in ''|'#'*) continue ;; esac
    if [ ! -e "$dir/$link" ]; then
      echo "check_html: $page: broken link $link" >&2
      fail=1
    fi
  done < <(grep -oE '(href|src)="[^"]*"' "$page" | sed -E 's/^(href|src)="//; s/"$//')
done

browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  echo "check_html: chromium not installed; render check skipped (apt-get install -y chromium)"
  if [ "${REQUIRE_CHROMIUM:-0}" = 1 ]; then exit 1; fi
  exit "$fail"
fi

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for page in "${pages[@]}"; do
  out="$tmp/shot.png"
  if [ -n "$shot" ] && [ "$page" = "$target" ]; then out="$shot"; fi
  abs=$(cd "$(dirname "$page")" && pwd)/$(basename "$page")
  if ! timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-background-networking \
      --disable-component-update --disable-sync --no-first-run --user-data-dir="$tmp/profile" \
      --window-size=1280,2000 --virtual-time-budget=5000 --screenshot="$out" "file://$abs" \
      >"$tmp/log" 2>&1; then
    echo "check_html: $page: chromium failed:" >&2
    tail -5 "$tmp/log" >&2
    fail=1
    continue
  fi
  size=$(stat -c %s "$out" 2>/dev/null || echo 0)
  if [ "$size" -lt 20000 ]; then
    echo "check_html: $page: screenshot $out is $size bytes (blank page?)" >&2
    fail=1
  else
    echo "check_html: $page: rendered ($size-byte screenshot)"
  fi
done
exit "$fail"
