#!/usr/bin/env bash
# Prepares everything `vcan/run_guest.py` boots from, once: the host packages (QEMU, busybox,
# kmod, can-utils), a Debian 6.1 kernel with CAN support unpacked into a cache folder and pruned
# to vmlinuz plus the modules the guest needs (and the uncompressed vmlinux, which boots faster),
# and virtme-ng in the project's venv. Idempotent: a run with a warm cache checks and returns in
# well under a second and downloads nothing.
#
# Cache layout: kernel/boot/vmlinu[xz]-VERSION, kernel/lib/modules/VERSION/, kernel/VERSION and
# kernel/MODULES (what was kept: a change of the lists below rebuilds the kernel folder).
#
# The kernel package is unpacked, never installed on the host. udev is never installed: on this
# kind of host it pulls a systemd upgrade.
#
# Environment: AFSMC_VCAN_CACHE (default <repo>/.cache/vcan), VENV (default <repo>/.venv).
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
CACHE=${AFSMC_VCAN_CACHE:-$REPO/.cache/vcan}
VENV=${VENV:-$REPO/.venv}
case $VENV in /*) ;; *) VENV=$REPO/$VENV ;; esac

HOST_PACKAGES=(qemu-system-x86 busybox-static kmod can-utils)
# Packages whose installation would change the host's init system: refuse rather than upgrade.
FORBIDDEN_PACKAGES='udev|systemd|systemd-sysv|libsystemd0|libsystemd-shared|libudev1'
VIRTME_NG_VERSION=1.42
# Kernel modules the guest loads, by module name ('-' and '_' are the same to modprobe); a
# trailing '*' matches a prefix. Their dependencies are kept too, from modules.dep.
KEEP_MODULES=(can can_raw can_bcm can_gw vcan vxcan can_dev 9p 9pnet 9pnet_virtio netfs fscache
	fuse virtiofs overlay 'virtio*')
# Matched by 'virtio*' but not needed: they would drag in DRM, crypto and NVDIMM.
DROP_MODULES=(virtio_gpu virtio_crypto virtio_mem virtio_pmem virtio_dma_buf)

export DEBIAN_FRONTEND=noninteractive

log() { printf 'vcan/prepare: %s\n' "$*" >&2; }
die() {
	log "error: $*"
	exit 1
}

apt_updated=0
apt_update_once() {
	if [[ $apt_updated == 0 ]]; then
		log "apt-get update"
		apt-get update -qq || die "apt-get update failed"
		apt_updated=1
	fi
}

has_candidate() { # PACKAGE: true when apt knows a version of it that it could install
	local candidate
	candidate=$(apt-cache policy "$1" 2>/dev/null | awk '/Candidate:/ {print $2}')
	[[ -n $candidate && $candidate != "(none)" ]]
}

ensure_host_packages() {
	local missing=() pkg
	for pkg in "${HOST_PACKAGES[@]}"; do
		[[ $(dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null || true) == 'install ok installed' ]] ||
			missing+=("$pkg")
	done
	[[ ${#missing[@]} == 0 ]] && return 0
	[[ $(id -u) == 0 ]] || die "host packages missing (${missing[*]}): run this as root"
	for pkg in "${missing[@]}"; do
		has_candidate "$pkg" || apt_update_once
	done
	local plan
	plan=$(apt-get -s install --no-install-recommends "${missing[@]}" 2>&1) ||
		die "apt-get cannot plan installing ${missing[*]}: $plan"
	if grep -Eq "^Inst ($FORBIDDEN_PACKAGES) " <<<"$plan"; then
		die "installing ${missing[*]} would install or upgrade: $(grep -Eo "^Inst ($FORBIDDEN_PACKAGES) " <<<"$plan" | cut -d' ' -f2 | tr '\n' ' ')- refusing"
	fi
	log "apt-get install ${missing[*]}"
	if ! apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null; then
		# A stale package list names files the mirror no longer has: refresh once and retry.
		apt_update_once
		apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null ||
			die "apt-get install ${missing[*]} failed"
	fi
}

newest_kernel_package() {
	{ apt-cache pkgnames linux-image-6.1. 2>/dev/null || true; } |
		{ grep -E '^linux-image-6\.1\.[0-9]+-[0-9]+-amd64$' || true; } | sort -V | tail -n 1
}

# Keeps the modules named in KEEP_MODULES and everything they depend on; prints the kept
# paths relative to the modules folder.
kept_module_paths() { # MODULES_DEP
	local patterns=() name
	for name in "${KEEP_MODULES[@]}"; do
		name=${name//-/_}
		patterns+=("${name//\*/.*}")
	done
	local regex drop
	regex="^($(
		IFS='|'
		echo "${patterns[*]}"
	))$"
	drop="^($(
		IFS='|'
		echo "${DROP_MODULES[*]}"
	))$"
	awk -v want="$regex" -v drop="$drop" '
		{
			path = $1; sub(/:$/, "", path)
			name = path; sub(/.*\//, "", name); sub(/\.ko(\.[a-z]+)?$/, "", name); gsub(/-/, "_", name)
			if (name ~ want && name !~ drop) { keep[path] = 1; for (i = 2; i <= NF; i++) keep[$i] = 1 }
		}
		END { for (p in keep) print p }
	' "$1"
}

ensure_kernel() {
	local selection="keep ${KEEP_MODULES[*]}; drop ${DROP_MODULES[*]}"
	if [[ -s $CACHE/kernel/VERSION ]]; then
		local version
		version=$(<"$CACHE/kernel/VERSION")
		if [[ -f $CACHE/kernel/boot/vmlinuz-$version &&
			-f $CACHE/kernel/lib/modules/$version/modules.dep &&
			$(cat "$CACHE/kernel/MODULES" 2>/dev/null) == "$selection" ]]; then
			return 0
		fi
		log "kernel cache $CACHE/kernel is incomplete or has another module selection: rebuilding it"
	fi
	local pkg
	pkg=$(newest_kernel_package)
	if [[ -z $pkg ]]; then
		apt_update_once
		pkg=$(newest_kernel_package)
		[[ -n $pkg ]] || die "apt knows no linux-image-6.1.*-amd64 package"
	fi
	local version=${pkg#linux-image-}
	local download=$CACHE/download stage=$CACHE/kernel.new
	rm -rf "$download" "$stage"
	mkdir -p "$download"
	log "apt-get download $pkg"
	if ! (cd "$download" && apt-get download -qq "$pkg" 2>/dev/null); then
		apt_update_once
		(cd "$download" && apt-get download -qq "$pkg") || die "apt-get download $pkg failed"
	fi
	local deb
	deb=$(ls "$download"/*.deb)
	dpkg -x "$deb" "$stage" || die "dpkg -x $deb failed"
	rm -rf "$download"

	# Newer packages put the modules under usr/lib; the cache keeps them under lib.
	if [[ ! -d $stage/lib/modules/$version && -d $stage/usr/lib/modules/$version ]]; then
		mkdir -p "$stage/lib/modules"
		mv "$stage/usr/lib/modules/$version" "$stage/lib/modules/"
	fi
	local moddir=$stage/lib/modules/$version
	[[ -f $stage/boot/vmlinuz-$version ]] || die "$deb has no boot/vmlinuz-$version"
	[[ -d $moddir ]] || die "$deb has no lib/modules/$version"
	depmod -b "$stage" "$version" || die "depmod on the unpacked $pkg failed"

	local keep
	keep=$(kept_module_paths "$moddir/modules.dep")
	[[ -n $keep ]] || die "none of the wanted modules is in $pkg"
	local name
	for name in vcan can_raw 9pnet_virtio; do
		grep -Eq "/${name//_/[_-]}\.ko" <<<"$keep" || die "$pkg has no module $name"
	done
	(cd "$moddir" && find kernel -name '*.ko*' -type f) | { grep -vxF -f <(printf '%s\n' "$keep") || true; } |
		(cd "$moddir" && xargs -r rm -f)
	find "$moddir" -mindepth 1 -type d -empty -delete
	find "$stage" -mindepth 1 -maxdepth 1 ! -name boot ! -name lib -exec rm -rf {} +
	find "$stage/lib" -mindepth 1 -maxdepth 1 ! -name modules -exec rm -rf {} +
	find "$stage/boot" -mindepth 1 ! -name "vmlinuz-$version" -exec rm -rf {} +
	depmod -b "$stage" "$version" || die "depmod on the pruned $pkg failed"
	echo "$selection" >"$stage/MODULES"
	echo "$version" >"$stage/VERSION"

	rm -rf "$CACHE/kernel"
	mv "$stage" "$CACHE/kernel"
	log "kernel $version: $(wc -l <"$CACHE/kernel/lib/modules/$version/modules.dep") modules, $(du -sh "$CACHE/kernel" | cut -f1)"
}

# QEMU boots the uncompressed kernel through its PVH entry, saving the guest from decompressing
# it; the compressed one stays as the fallback when no vmlinux can be extracted.
ensure_vmlinux() {
	local version boot
	version=$(<"$CACHE/kernel/VERSION")
	boot=$CACHE/kernel/boot
	[[ -f $boot/vmlinux-$version || -f $boot/vmlinux-$version.unsupported ]] && return 0
	log "extracting vmlinux-$version"
	local status=0
	"$VENV/bin/python" "$REPO/vcan/extract_vmlinux.py" "$boot/vmlinuz-$version" \
		"$boot/vmlinux-$version" || status=$?
	case $status in
	0) ;;
	2)
		log "no vmlinux in vmlinuz-$version: booting the compressed kernel"
		touch "$boot/vmlinux-$version.unsupported"
		;;
	*) die "extracting vmlinux-$version failed" ;;
	esac
}

ensure_virtme_ng() {
	local installed
	installed=$("$VENV/bin/python" -c 'import importlib.metadata as m; print(m.version("virtme-ng"))' 2>/dev/null || true)
	[[ $installed == "$VIRTME_NG_VERSION" && -x $VENV/bin/vng ]] && return 0
	log "pip install virtme-ng==$VIRTME_NG_VERSION into $VENV"
	"$VENV/bin/pip" install --quiet "virtme-ng==$VIRTME_NG_VERSION" ||
		die "pip install virtme-ng==$VIRTME_NG_VERSION failed"
}

# matplotlib's font cache, built on the host: the guest copies it (its root is read-only) rather
# than scanning every font over 9p on the first import of each boot. Same root, same font paths.
ensure_matplotlib_cache() {
	[[ -n $(find "$CACHE/mplconfig" -maxdepth 1 -name 'fontlist-*.json' 2>/dev/null) ]] && return 0
	"$VENV/bin/python" -c 'import matplotlib' 2>/dev/null || return 0
	log "building matplotlib's font cache in $CACHE/mplconfig"
	mkdir -p "$CACHE/mplconfig"
	MPLCONFIGDIR=$CACHE/mplconfig "$VENV/bin/python" -c 'import matplotlib.font_manager' ||
		die "building matplotlib's font cache failed"
}

[[ -x $VENV/bin/python ]] || die "no venv at $VENV: run \`make test\` first"
mkdir -p "$CACHE"
exec 9>"$CACHE/.prepare.lock"
flock 9
ensure_host_packages
ensure_kernel
ensure_vmlinux
ensure_virtme_ng
ensure_matplotlib_cache
log "ready: kernel $(<"$CACHE/kernel/VERSION") in $CACHE/kernel"
