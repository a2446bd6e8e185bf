"""Compare the output of predict_and_control (the C example) with tme.Predictor and
tme.control.Controller on the same model, inputs and configuration.

    python compare.py MODEL INPUTS CONFIG C_OUTPUT

The C program calls the same Rust functions (tme-core's Predictor.predict and
Controller.step, through the C ABI instead of pyo3) on the same doubles, and prints
them with %.17g, which reads back to the same double: the tolerance is zero, every
number must be equal bit for bit. Exits 1 on the first mismatch.
"""

from __future__ import annotations

import sys

import numpy as np
import tme
from tme.control import ControlConfig, Controller

TME_OK = 0
TME_E_NON_FINITE = -3
HOLD = {"free": 0, "holding": 1, "releasing": 2}


def fail(message: str) -> None:
    print(f"compare.py: MISMATCH: {message}", file=sys.stderr)
    sys.exit(1)


def same(c_text: str, value: float, what: str) -> None:
    c_value = float(c_text)
    # Equal as doubles, and the same sign of zero.
    if not (c_value == value and np.signbit(c_value) == np.signbit(value)):
        fail(f"{what}: C printed {c_text}, Python has {value!r}")


def main(model: str, inputs: str, config: str, c_output: str) -> None:
    with open(c_output) as f:
        lines = [line.split() for line in f if line.strip()]
    predictor = tme.Predictor.load(model)
    n_in, n_out = predictor.n_inputs, predictor.prediction_len
    with open(inputs) as f:
        values = np.array([float(t) for t in f.read().split()], dtype=np.float64)
    rows = values.reshape(-1, n_in)
    shape = tuple(predictor.input_shape)

    expected_header = ["predictor", str(n_in), str(n_out)]
    if lines[0] != expected_header:
        fail(f"header: C printed {lines[0]}, expected {expected_header}")
    predicts = [ln for ln in lines if ln[0] == "predict"]
    steps = [ln for ln in lines if ln[0] == "step"]
    if len(predicts) != len(rows) or len(steps) != len(rows):
        fail(f"{len(rows)} rows, {len(predicts)} predict and {len(steps)} step lines")

    compared = 0
    for r, (row, line) in enumerate(zip(rows, predicts, strict=True)):
        if int(line[1]) != r:
            fail(f"predict line {line} out of order")
        code = int(line[2])
        out = np.empty(n_out)
        try:
            predictor.predict_one(np.ascontiguousarray(row.reshape(shape)), out=out)
        except ValueError as e:
            if code != TME_E_NON_FINITE or np.isfinite(row).all():
                fail(f"predict row {r}: Python raised {e!r}, C returned {code}")
            continue
        if code != TME_OK or len(line) != 3 + n_out:
            fail(f"predict row {r}: Python predicted, C printed {line}")
        for j in range(n_out):
            same(line[3 + j], float(out[j]), f"predict row {r} output {j}")
            compared += 1

    controller = Controller(model, ControlConfig.load(config))
    n_rows = len(rows)
    holds, valid = set(), 0
    for r, (row, line) in enumerate(zip(rows, steps, strict=True)):
        contact = 2 * r >= n_rows
        cmd = controller.step(np.ascontiguousarray(row.reshape(shape)), contact=contact)
        code = int(line[2])
        want_code = TME_OK if cmd.valid else TME_E_NON_FINITE
        if code != want_code:
            fail(f"step {r}: C returned {code}, Python's command has valid={cmd.valid}")
        same(line[3], cmd.arm_velocity, f"step {r} arm_velocity")
        same(line[4], cmd.hand_rate, f"step {r} hand_rate")
        same(line[5], cmd.hand_posture, f"step {r} hand_posture")
        flags = [int(line[6]), int(line[7]), line[8]]
        if flags != [HOLD[cmd.hold], int(cmd.valid), "0"]:
            fail(f"step {r}: C printed {line[6:]}, Python has {cmd!r}")
        compared += 3
        holds.add(cmd.hold)
        valid += cmd.valid
    # The run must exercise something: valid and safe commands, and the holding state.
    if valid == 0 or valid == n_rows or "holding" not in holds:
        fail(f"too little exercised: {valid} valid steps, states {sorted(holds)}")
    print(
        f"compare.py: {len(rows)} rows, {compared} numbers equal bit for bit between C "
        f"and Python ({valid} valid steps, hold states {sorted(holds)})"
    )


if __name__ == "__main__":
    if len(sys.argv) != 5:
        sys.exit(__doc__)
    main(*sys.argv[1:])
