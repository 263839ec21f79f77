"""Builds the compiled CPU kernels (pbjax.planners._astar_ffi: A* and Dijkstra; _sprm_ffi: sPRM's
roadmap and query; pbjax.nets._gppn_ffi: the GPPN recurrence), XLA FFI handlers, and pbjax.planners._segment (the OMPL planners' exact
segment test, a plain CPython extension without JAX).

Everything else about the package is in pyproject.toml. The kernels are plain C++17 against the
XLA FFI headers that jaxlib ships (jaxlib is a build requirement, so they are there in an
isolated build). They are optional: where one cannot be built the install goes on and its
planners run their JAX kernels instead (with a warning, once).
"""

import os

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext


class BuildExt(build_ext):
    """Adds the XLA FFI headers of the jaxlib in the build environment to the include path."""

    def build_extensions(self):
        try:
            import jaxlib
        except ImportError as e:  # only reachable without build isolation
            raise RuntimeError(f"building pbjax.planners._astar_ffi needs jaxlib for the XLA FFI headers: {e}") from e
        include = os.path.join(os.path.dirname(jaxlib.__file__), "include")
        version = getattr(jaxlib, "__version__", None) or getattr(jaxlib.version, "__version__", "unknown")
        for ext in self.extensions:
            ext.include_dirs.append(include)
            ext.define_macros.append(("PBJAX_JAXLIB_VERSION", f'"{version}"'))
        super().build_extensions()


setup(
    ext_modules=[
        Extension(
            "pbjax.planners._astar_ffi",
            sources=["pbjax/planners/_csrc/astar_ffi.cc"],
            depends=["pbjax/planners/_csrc/ffi_module.h"],
            language="c++",
            # -ffp-contract=off: no fused multiply-add, so the heuristic's float32 values are
            # those of the JAX kernel bit for bit
            extra_compile_args=["-std=c++17", "-O3", "-ffp-contract=off", "-fvisibility=hidden"],
            optional=True,
        ),
        Extension(  # sPRM's roadmap and query (pbjax.planners.sprm_jax), same flags and headers
            "pbjax.planners._sprm_ffi",
            sources=["pbjax/planners/_csrc/sprm_ffi.cc"],
            depends=["pbjax/planners/_csrc/ffi_module.h"],
            language="c++",
            extra_compile_args=["-std=c++17", "-O3", "-ffp-contract=off", "-fvisibility=hidden"],
            optional=True,
        ),
        Extension(  # the GPPN recurrence (pbjax.nets.gppn); fused multiply-adds allowed: it matches JAX up to rounding
            "pbjax.nets._gppn_ffi",
            sources=["pbjax/nets/_csrc/gppn_ffi.cc"],
            depends=["pbjax/nets/_csrc/gppn_kernel.inc", "pbjax/planners/_csrc/ffi_module.h"],
            language="c++",
            extra_compile_args=["-std=c++17", "-O3", "-fvisibility=hidden", "-Wno-psabi"],
            optional=True,
        ),
        Extension(  # the OMPL adapter's segment test (pbjax.planners._grid); plain C, no XLA headers
            "pbjax.planners._segment",
            sources=["pbjax/planners/_csrc/segment.c"],
            # -ffp-contract=off: the same roundings as the Python reference, ExactGrid._free2/_free3
            extra_compile_args=["-O2", "-ffp-contract=off", "-fvisibility=hidden"],
            optional=True,
        ),
    ],
    cmdclass={"build_ext": BuildExt},
)
