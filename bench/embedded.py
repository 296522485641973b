"""``make embedded``: every generated filter in single precision, cross-compiled for a Cortex-M4F, beside a
hand-written single-precision loop for the same filter; writes a section of bench/results.md.

For each model file with a ``[codegen]`` table: the single-precision C (as ``fdi-symbolic codegen --precision
single`` writes it) and a plain float loop over dense A, B, C, D (what an embedded engineer writes first) are built
with ``arm-none-eabi-gcc -O2 -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard`` and the strict warning
flags.  Reported: code size of the step function, its stack (``-fstack-usage``), double-precision or library
calls, the instructions executed per sample (a bare-metal image run 100 samples on QEMU's ``mps2-an386``, a
Cortex-M4 board, counting the instructions of the translated blocks inside the step function), and the accuracy of
both against double precision on the standard record of ``fdi_symbolic.codegen.accuracy`` (the hand loop compiled for the
host: the same IEEE binary32 operations).  Without the toolchain it says so and writes nothing.
"""

from __future__ import annotations

import argparse
import ctypes
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from fdi_symbolic import TransferMatrixModel  # noqa: E402
from fdi_symbolic.codegen.accuracy import calibrated_record, measure_precision  # noqa: E402
from fdi_symbolic.codegen.generate import codegen_filter, write_model_code  # noqa: E402
from fdi_symbolic.codegen.precision import float32_literal  # noqa: E402
from fdi_symbolic.files import write_file  # noqa: E402

OUT = ROOT / "bench" / "results.md"
ARCH = ["-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard"]
STRICT = ["-std=c99", "-O2", "-Wall", "-Wextra", "-Wconversion", "-Wdouble-promotion", "-Wshadow", "-pedantic",
          "-Werror"]
SECTION = "## On a microcontroller (Cortex-M4F, single precision; `make embedded`)"


def hand_loop(filt, name: str) -> str:
    """A plain single-precision loop over dense A, B, C, D: the baseline an embedded engineer writes first."""
    def arr(M):
        return "{" + ", ".join("{" + ", ".join(float32_literal(v) for v in row) + "}" for row in M) + "}"
    nx, nz, nr = filt.nx, filt.nz, filt.nr
    return f"""/* hand-written baseline: direct form, dense matrices, float */
#define NX {nx}
#define NZ {nz}
#define NR {nr}
static const float A[NX][NX] = {arr(filt.A)};
static const float B[NX][NZ] = {arr(filt.B)};
static const float C[NR][NX] = {arr(filt.C)};
static const float D[NR][NZ] = {arr(filt.D)};

int {name}_step(float *x, const float *z, const float *p, float *r);
int {name}_step(float *x, const float *z, const float *p, float *r)
{{
    float xn[NX];
    int i, j;
    (void)p;
    for (i = 0; i < NR; ++i) {{
        float acc = 0.0f;
        for (j = 0; j < NX; ++j) acc += C[i][j] * x[j];
        for (j = 0; j < NZ; ++j) acc += D[i][j] * z[j];
        r[i] = acc;
    }}
    for (i = 0; i < NX; ++i) {{
        float acc = 0.0f;
        for (j = 0; j < NX; ++j) acc += A[i][j] * x[j];
        for (j = 0; j < NZ; ++j) acc += B[i][j] * z[j];
        xn[i] = acc;
    }}
    for (i = 0; i < NX; ++i) x[i] = xn[i];
    return 0;
}}

int {name}_run(float *x, const float *Z, long n, const float *p, float *R);
int {name}_run(float *x, const float *Z, long n, const float *p, float *R)
{{
    long k;
    for (k = 0; k < n; ++k) {name}_step(x, Z + k * NZ, p, R + k * NR);
    return 0;
}}
"""


BOARD = """/* bare-metal harness for QEMU mps2-an386 (Cortex-M4): 100 samples, then a breakpoint loop */
extern int STEP(float *x, const float *z, const float *p, float *r);
static float x[NXS + 1], z[NZ], r[NR];
void reset_handler(void);
void reset_handler(void)
{
    volatile unsigned int *cpacr = (unsigned int *)0xE000ED88u;
    int k, j;
    *cpacr |= 0xFu << 20;                          /* enable the FPU (CP10, CP11) */
    __asm volatile ("dsb\\n isb");
    for (j = 0; j < NZ; ++j) z[j] = 1.0f + (float)j;
    for (k = 0; k < 100; ++k) STEP(x, z, 0, r);
    for (;;) __asm volatile ("bkpt #0");
}
__attribute__((section(".vectors"), used)) static void (*const vectors[2])(void) = {
    (void (*)(void))0x20008000u, reset_handler };
"""

LINK = """MEMORY { FLASH (rx) : ORIGIN = 0x00000000, LENGTH = 4M  RAM (rwx) : ORIGIN = 0x20000000, LENGTH = 4M }
SECTIONS {
  .text : { KEEP(*(.vectors)) *(.text*) *(.rodata*) } > FLASH
  .data : { *(.data*) } > RAM AT > FLASH
  .bss : { *(.bss*) *(COMMON) } > RAM
}
"""


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def cross(src: Path, work: Path, name: str, nxs: int, nz: int, nr: int, qemu: str | None) -> dict:
    """Cross-compile *src*; size, stack and calls of ``<name>_step``; instructions per sample on QEMU."""
    obj = work / (src.stem + ".o")
    r = _run(["arm-none-eabi-gcc", *STRICT, *ARCH, "-ffunction-sections", "-fstack-usage", "-I", str(src.parent),
              "-c", str(src), "-o", str(obj)])
    if r.returncode:
        raise SystemExit(f"cross build of {src} failed:\n{r.stderr}")
    nm = _run(["arm-none-eabi-nm", "--print-size", str(obj)]).stdout
    size = next(int(line.split()[1], 16) for line in nm.split("\n") if line.endswith(f" {name}_step"))
    undefined = sorted({line.split()[-1] for line in nm.split("\n") if " U " in line})
    su = (work / (src.stem + ".su")).read_text()
    stack = next(line.split()[-2] + " B" for line in su.splitlines() if f":{name}_step\t" in line)
    text = int(_run(["arm-none-eabi-size", str(obj)]).stdout.splitlines()[1].split()[0])
    out = {"step_bytes": size, "text_bytes": text, "stack": stack, "calls": undefined or ["none"]}
    if qemu:
        out["insns"] = _instructions(obj, work, name, nxs, nz, nr, qemu)
    return out


def _instructions(obj: Path, work: Path, name: str, nxs: int, nz: int, nr: int, qemu: str) -> float | None:
    """Instructions executed per sample inside ``<name>_step`` (QEMU's in_asm and exec traces, 100 samples)."""
    board = work / f"board_{obj.stem}.c"
    write_file(board, BOARD.replace("STEP", f"{name}_step").replace("NXS", str(nxs)).replace("NZ", str(nz))
               .replace("NR", str(nr)))
    write_file(work / "link.ld", LINK)
    elf = work / f"{obj.stem}.elf"
    r = _run(["arm-none-eabi-gcc", "-O2", *ARCH, "-nostdlib", "-nostartfiles", "-T", str(work / "link.ld"),
              str(board), str(obj), "-o", str(elf)])
    if r.returncode:
        print(f"  (no QEMU count: the board image did not link: {r.stderr.strip()[-200:]})")
        return None
    sym = _run(["arm-none-eabi-nm", "--print-size", str(elf)]).stdout
    addr, size = next((int(a, 16), int(s, 16)) for a, s, _, n in (line.split() for line in sym.splitlines()
                                                                    if len(line.split()) == 4) if n == f"{name}_step")
    log = work / f"{obj.stem}.log"
    try:
        _run([qemu, "-M", "mps2-an386", "-nographic", "-monitor", "none", "-serial", "none", "-kernel", str(elf),
              "-d", "in_asm,exec,nochain", "-D", str(log)], timeout=4)
    except subprocess.TimeoutExpired:
        pass                                          # the image ends in a breakpoint loop
    if not log.exists():
        return None
    blocks: dict[int, int] = {}
    current, count, executed = None, 0, 0
    for line in log.read_text(errors="replace").splitlines():
        m = re.match(r"0x([0-9a-f]{8}):\s", line)
        if line.startswith("IN:"):
            if current is not None:
                blocks[current] = count
            current, count = None, 0
        elif m:
            if current is None:
                current = int(m.group(1), 16)
            count += 1
        elif "Trace" in line:
            if current is not None:
                blocks[current] = count
                current = None
            t = re.search(r"/([0-9a-f]{8})/", line) or re.search(r"\[[0-9a-f]+/([0-9a-f]+)/", line)
            if t:
                pc = int(t.group(1), 16)
                if addr <= pc < addr + size:
                    executed += blocks.get(pc, 0)
    return executed / 100 if executed else None


def _insns(res: dict) -> str:
    n = res.get("insns")
    return "-" if n is None else f"{n:.0f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--no-write", action="store_true", help="print the table, leave bench/results.md alone")
    args = ap.parse_args()
    if shutil.which("arm-none-eabi-gcc") is None:
        print("make embedded: arm-none-eabi-gcc is not installed (Debian: apt-get install gcc-arm-none-eabi); "
              "nothing cross-compiled, bench/results.md left alone")
        return 0
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        print("make embedded: qemu-system-arm is not installed (apt-get install qemu-system-arm): no instruction "
              "counts")
    rows = []
    work = Path(tempfile.mkdtemp(prefix="fdi-embedded-"))
    for path in sorted((ROOT / "models").glob("*.toml")):
        model = TransferMatrixModel.from_file(path)
        if not model.options.codegen.declared:
            continue
        gen = work / model.name
        write_model_code(model, out=gen, langs=("c",), precision="single")
        filt, _ = codegen_filter(model, runtime=False, precision="single")
        hand = work / f"{model.name}_hand.c"
        write_file(hand, hand_loop(filt, f"{model.name}_hand"))
        ours = cross(gen / f"{model.name}.c", work, model.name, 2 * filt.nx, filt.nz, filt.nr, qemu)
        base = cross(hand, work, f"{model.name}_hand", filt.nx, filt.nz, filt.nr, qemu)
        # accuracy on the standard record, thresholds as the generated header states them
        Z, th, R = calibrated_record(model, filt)
        gen_acc = measure_precision(filt, Z, th, reference=R).fraction.max()
        lib = work / f"lib{model.name}_hand.so"
        subprocess.run(["gcc", "-O2", "-std=c99", "-shared", "-fPIC", str(hand), "-o", str(lib)], check=True)
        fn = ctypes.CDLL(str(lib))[f"{model.name}_hand_run"]
        P = ctypes.POINTER(ctypes.c_float)
        Zf = np.ascontiguousarray(Z, dtype=np.float32)
        Rf = np.empty((Z.shape[0], filt.nr), dtype=np.float32)
        fn(np.zeros(filt.nx, np.float32).ctypes.data_as(P), Zf.ctypes.data_as(P), ctypes.c_long(Z.shape[0]), None,
           Rf.ctypes.data_as(P))
        hand_acc = (np.max(np.abs(Rf.astype(float) - R), axis=0) / th).max()
        for what, res, acc in ((f"{model.name}: generated (compensated delta form, NaN check)", ours, gen_acc),
                               (f"{model.name}: hand-written float loop (direct form, dense)", base, hand_acc)):
            rows.append(f"| {what} | {res['step_bytes']} | {res['text_bytes']} | {res['stack']} | "
                        f"{', '.join(res['calls'])} | "
                        f"{_insns(res)} | {acc:.1e} |")
    table = [SECTION, "",
             "`arm-none-eabi-gcc` " + _run(["arm-none-eabi-gcc", "-dumpversion"]).stdout.strip()
             + " `-O2 " + " ".join(ARCH) + "` with `-Wall -Wextra -Wconversion -Wdouble-promotion -Wshadow -pedantic "
             "-Werror`. Instructions per sample: executed inside the step function on QEMU's mps2-an386 "
             "(Cortex-M4), 100 samples; on a Cortex-M4F most of these take one cycle (loads and stores two, "
             "pipelined when consecutive). Accuracy: worst |r float - r double| over 10^6 samples of "
             "`fdi_symbolic.codegen.accuracy.precision_record`, as a fraction of the thresholds the header states.", "",
             "| filter | step function [B] | object .text [B] | stack | calls | instructions / sample | "
             "worst error / threshold |",
             "|---|---|---|---|---|---|---|", *rows, ""]
    print("\n".join(table))
    if not args.no_write:
        text = OUT.read_text() if OUT.exists() else ""
        if SECTION in text:
            a = text.index(SECTION)
            b = text.find("\n## ", a + len(SECTION))
            text = text[:a] + "\n".join(table) + (text[b:] if b >= 0 else "")
        else:
            text = text.rstrip("\n") + "\n\n" + "\n".join(table)
        write_file(OUT, text if text.endswith("\n") else text + "\n")
        print(f"wrote {OUT}")
    shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
