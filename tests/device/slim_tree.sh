#!/usr/bin/env bash
# Takes the large tracked files out of the git index for a while, for tools that copy a
# working tree (tracked files and untracked ones git does not ignore) to another machine
# and limit its size. This repository's tracked files are about 91 MiB, nearly all
# weights and reference dumps that neither tests/device/gpu_figures.sh nor
# weights/train/device_train.sh reads from the tree (the latter takes the one weights
# file it trains). `slim` takes them out of the index (the files stay on disk) and
# ignores them through .git/info/exclude; `restore` puts them back in the index as the
# commit `slim` saw had them and removes the exclude lines. Commit nothing in between: a
# commit then would delete them from history (`restore` says so if HEAD moved).
#
#   bash tests/device/slim_tree.sh slim             # before copying the tree
#   bash tests/device/slim_tree.sh restore          # after it
#   bash tests/device/slim_tree.sh size [EXTRA...]  # MiB that would be copied, with extra paths
set -euo pipefail
cd "$(git rev-parse --show-toplevel)"
exclude=$(git rev-parse --git-path info/exclude)
state=$(git rev-parse --git-path slim_tree.state)
begin="# slim_tree.sh: begin" end="# slim_tree.sh: end"

travelling_mib() {
    { git ls-files -z --cached --others --exclude-standard | xargs -0 stat -c %s 2>/dev/null
      [ $# -gt 0 ] && find "$@" -type f -printf '%s\n'; } |
        awk '{ s += $1 } END { printf "%.1f\n", s / 2 ^ 20 }'
}

case ${1:-} in
    slim)
        if [ -f "$state" ]; then
            echo "slim_tree.sh: already slim (run 'restore' first)" >&2
            exit 1
        fi
        if ! git diff --cached --quiet; then
            echo "slim_tree.sh: the index has staged changes; commit or unstage them first" >&2
            exit 1
        fi
        mapfile -t heavy < <(git ls-files -- 'weights/*.safetensors' tests/reference/dumps)
        # The state file: the commit, then the files taken out.
        { git rev-parse HEAD; printf '%s\n' "${heavy[@]}"; } >"$state"
        git rm -q --cached -- "${heavy[@]}"
        mkdir -p "$(dirname "$exclude")"
        { echo "$begin"; printf '/%s\n' "${heavy[@]}"; echo "$end"; } >>"$exclude"
        echo "slim: ${#heavy[@]} files out of the index; $(travelling_mib) MiB would travel before the carried paths (limit 64 MiB)"
        ;;
    restore)
        if [ ! -f "$state" ]; then
            echo "slim_tree.sh: not slim (no $state)" >&2
            exit 1
        fi
        mapfile -t lines <"$state"
        saved=${lines[0]} heavy=("${lines[@]:1}")
        git reset -q "$saved" -- "${heavy[@]}"
        sed -i "/^$begin\$/,/^$end\$/d" "$exclude"
        git ls-files --error-unmatch -- "${heavy[@]}" >/dev/null
        rm "$state"
        if [ "$(git rev-parse HEAD)" != "$saved" ]; then
            echo "slim_tree.sh: HEAD moved since 'slim' ($saved): check 'git show --stat HEAD' for deleted weights;" \
                "the index holds them again, so the next commit puts them back" >&2
        fi
        echo "restored ${#heavy[@]} files: $(travelling_mib) MiB would travel"
        ;;
    size) shift; echo "$(travelling_mib "$@") MiB would travel" ;;
    *)
        echo "usage: bash tests/device/slim_tree.sh slim|restore|size [CARRY...]" >&2
        exit 2
        ;;
esac
