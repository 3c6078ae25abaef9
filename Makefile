# The two set-up commands of the README: `make demo` and `make test`.
# Each bootstraps the virtual environment at .venv/ on first use.
PY ?= python3
VENV := .venv
STAMP := $(VENV)/.installed
SNAKE := $(VENV)/bin/snake

.PHONY: demo test bench venv clean system-deps

$(STAMP): pyproject.toml
	test -x $(VENV)/bin/python || $(PY) -m venv $(VENV)
	$(VENV)/bin/python -m pip install --quiet --upgrade pip
	$(VENV)/bin/python -m pip install --quiet -e '.[sim,dev,deploy]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(SNAKE) demo

# The fault-injection tests need iproute2 and nftables (and root); install them when we can.
system-deps:
	@if ! command -v nft >/dev/null || ! command -v ip >/dev/null; then \
	  if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	    (apt-get install -y -q iproute2 nftables || (apt-get update -q && apt-get install -y -q iproute2 nftables)) >/dev/null; \
	  else echo "note: without root and apt-get, the network fault tests will be skipped"; fi; \
	fi
	@# the deploy tests start sshd on test hosts in namespaces
	@if ! [ -x /usr/sbin/sshd ] && [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
	  (apt-get install -y -q openssh-server || (apt-get update -q && apt-get install -y -q openssh-server)) >/dev/null 2>&1 \
	    || echo "note: openssh-server could not be installed; the SSH deploy test will be skipped"; \
	fi

test: $(STAMP) system-deps
	$(VENV)/bin/python -m pytest -q tests

clean:
	rm -rf $(VENV) build *.egg-info
