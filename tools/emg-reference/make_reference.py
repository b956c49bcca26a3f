"""Write tests/fixtures/emg_filters_scipy.json: reference responses of the EMG
Butterworth filters, computed with scipy.signal (butter, freqz, group_delay)."""

import json
import math
import os

import numpy as np
import scipy
from scipy import signal

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "..", "..", "tests", "fixtures", "emg_filters_scipy.json")

FS = 2000.0
FREQUENCIES = [1, 2, 5, 10, 20, 50, 100, 200, 450, 700, 900]  # Hz
GROUP_DELAY_FREQUENCIES = [0.5, 1, 2, 5]  # Hz

# (name, kind, cutoff Hz, order, fs Hz)
FILTERS = [
    ("highpass_20", "highpass", 20.0, 2, FS),
    ("lowpass_450", "lowpass", 450.0, 2, FS),
    ("lowpass_5", "lowpass", 5.0, 2, FS),
    ("lowpass_15_at_1000", "lowpass", 15.0, 2, 1000.0),
]


def floats(xs):
    return [float(x) for x in xs]


def design(kind, cutoff, order, fs):
    b, a = signal.butter(order, cutoff, btype=kind, output="ba", fs=fs)
    return b, a


def response(b, a, fs, freqs):
    _, h = signal.freqz(b, a, worN=np.asarray(freqs, dtype=float), fs=fs)
    return h


def main():
    filters = []
    responses = {}
    for name, kind, cutoff, order, fs in FILTERS:
        b, a = design(kind, cutoff, order, fs)
        h = response(b, a, fs, FREQUENCIES)
        responses[name] = h
        # Sanity check: a Butterworth filter is -3.01 dB (1/sqrt(2)) at its cutoff.
        hc = response(b, a, fs, [cutoff])[0]
        assert abs(abs(hc) - 1.0 / math.sqrt(2.0)) < 1e-9, (name, abs(hc))
        filters.append({
            "name": name,
            "kind": kind,
            "cutoff": float(cutoff),
            "order": order,
            "fs": float(fs),
            "b": floats(b),
            "a": floats(a),
            "magnitude": floats(np.abs(h)),
            "phase": floats(np.angle(h)),
        })

    # highpass_20 then lowpass_450, both at 2000 Hz: the responses multiply.
    band = responses["highpass_20"] * responses["lowpass_450"]

    b5, a5 = design("lowpass", 5.0, 2, FS)
    _, gd = signal.group_delay((b5, a5), w=np.asarray(GROUP_DELAY_FREQUENCIES, dtype=float), fs=FS)
    gd_seconds = np.asarray(gd) / FS  # samples -> seconds

    out = {
        "generator": "scipy %s, make_reference.py" % scipy.__version__,
        "fs": FS,
        "frequencies": FREQUENCIES,
        "filters": filters,
        "bandpass_20_450": {
            "magnitude": floats(np.abs(band)),
            "phase": floats(np.angle(band)),
        },
        "group_delay_lowpass_5": {
            "frequencies": GROUP_DELAY_FREQUENCIES,
            "seconds": floats(gd_seconds),
        },
    }
    with open(OUT, "w") as f:
        json.dump(out, f, indent=1)
        f.write("\n")
    print("wrote", os.path.normpath(OUT))


if __name__ == "__main__":
    main()
