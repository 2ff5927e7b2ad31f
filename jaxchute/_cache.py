"""JAX's persistent compilation cache, switched on with one call.

Compiling jaxchute's programs takes seconds; stored on disk, a later process loads them
instead (it still traces and lowers each program to find its cache key, which is why the
programs are kept small). No jaxchute program compiles a host callback (`throw=True`
raises from the statuses in Python, outside jit), so every one can be stored.
"""

import os
import pathlib

import jax

from ._programs import set_program_dir


def default_cache_dir() -> pathlib.Path:
    """`$JAXCHUTE_CACHE_DIR` if set and not empty, else `$XDG_CACHE_HOME/jaxchute`
    (`~/.cache/jaxchute`)."""
    env = os.environ.get("JAXCHUTE_CACHE_DIR")
    if env:
        return pathlib.Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base).expanduser() / "jaxchute"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> pathlib.Path:
    """Store every program jaxchute compiles in JAX's persistent compilation cache.

    Call it once, before the first computation; the command-line interface calls it for
    you. Compiled programs are then read back from `path` by later processes on this
    machine instead of being compiled again (JAX keys them by the program, the jax version
    and the device, so a stale entry is never used). The traced programs of the public
    entry points are kept there too (`path/programs`, keyed by jaxchute's source, the jax
    version and the static options), so that a later process does not trace them either.
    Like JAX's own cache, the directory is trusted: do not share it with untrusted users.

    **Arguments:**

    - `path`: the cache directory; default `default_cache_dir()`
      (`$JAXCHUTE_CACHE_DIR`, else `~/.cache/jaxchute`).

    **Returns:** the cache directory.

    It sets JAX's global options `jax_compilation_cache_dir` and, so that small programs
    are stored too, `jax_persistent_cache_min_compile_time_secs = 0` and
    `jax_persistent_cache_min_entry_size_bytes = 0`: other JAX programs of the same process
    are cached in the same directory.
    """
    path = pathlib.Path(default_cache_dir() if path is None else path).expanduser()
    path.mkdir(parents=True, exist_ok=True)
    unchanged = jax.config.jax_compilation_cache_dir == str(path)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    set_program_dir(path / "programs")
    if unchanged:  # on already, in this directory: nothing to re-read
        return path
    try:  # a cache already initialised by an earlier compilation is re-read from `path`
        from jax.experimental.compilation_cache import compilation_cache

        compilation_cache.reset_cache()
    except (ImportError, AttributeError):  # pragma: no cover - older or newer jax
        pass
    return path
