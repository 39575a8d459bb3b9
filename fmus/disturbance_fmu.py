"""Disturbance.fmu: a train of smooth body-frame force/moment pulses w.* (the stick pushes)."""

from __future__ import annotations

from controller.disturbance import FORCES, Pulse, PulseTrain
from fmus.table import TableSlave, Variable, vector

SLOTS = 10
OUT = [f"w.{f}" for f in FORCES]

# the outputs first: the table's first 6 doubles are where the train writes
VARIABLES = tuple(
    vector(OUT, "output", ["N"] * 3 + ["N.m"] * 3, "body-frame disturbance")
    + [
        row
        for i in range(1, SLOTS + 1)
        for row in (
            Variable(f"pulse{i}.t0", "parameter", 0.0, "s", f"pulse {i} start"),
            Variable(f"pulse{i}.duration", "parameter", 1.0, "s", f"pulse {i} duration", min=0.0),
            Variable(f"pulse{i}.dof", "parameter", 2, None, f"pulse {i} axis: 0=X 1=Y 2=Z 3=K 4=M 5=N"),
            Variable(f"pulse{i}.amplitude", "parameter", 0.0, None, f"pulse {i} peak (N or N m; 0 = unused)"),
        )
    ]
)


class Disturbance(TableSlave):
    """w(t) = sum of A_i sin^2(pi (t - t0_i) / T_i) on [t0_i, t0_i + T_i], each on one body axis."""

    VARIABLES = VARIABLES
    STATE = ("train", "start_time")
    DESCRIPTION = "Train of smooth body-frame force/moment pulses (scenario 4's stick pushes)"
    DOCUMENTATION = """
<p>The external pushes of scenario 4 of <!--paper-->, as a source of body-frame disturbance forces and moments
for a plant's <code>w.*</code> inputs. Up to ten pulses; pulse i acts on one body axis
(<code>pulse&lt;i&gt;.dof</code>: 0 = X, 1 = Y, 2 = Z in N, 3 = K, 4 = M, 5 = N in N m):</p>
<pre>
w(t) = sum over i of  A_i sin^2( pi (t - t0_i) / T_i )   for t0_i &lt;= t &lt;= t0_i + T_i,  0 otherwise
</pre>
<p>with A_i = <code>pulse&lt;i&gt;.amplitude</code> (N or N m, by its axis; 0 leaves the slot unused),
t0_i = <code>pulse&lt;i&gt;.t0</code> and T_i = <code>pulse&lt;i&gt;.duration</code> (s). Each pulse is smooth
(continuous with its first derivative). The outputs at the end of each step are the values at that time.</p>
"""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.train: PulseTrain | None = None

    def initialize(self):
        # every slot is validated under its own name; a zero amplitude just contributes nothing
        self.train = PulseTrain(
            (Pulse(self.v[f"pulse{i}.t0"], self.v[f"pulse{i}.duration"], int(self.v[f"pulse{i}.dof"]),
                   self.v[f"pulse{i}.amplitude"]) for i in range(1, SLOTS + 1)),
            out=self.v.doubles)
        self.report_kernel(self.train.kernel_notice)
        self.train.sample(self.start_time)

    def step(self, t, h):
        self.train.sample(t + h)

    def restored(self):
        if self.train is not None:
            self.train.rebind(self.v.doubles)
