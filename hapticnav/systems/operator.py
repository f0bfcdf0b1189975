"""The ``operator``: the scripted human's intent (hand target, hand on/off, feedback on/off)."""

from __future__ import annotations

from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from hapticnav.teleop.operator_model import OperatorModel, OperatorParams


class Operator(LeafSystem):
    """The schedule of :class:`~hapticnav.teleop.operator_model.OperatorParams`: where the
    hand wants the handle, whether it holds it, whether the feedback is displayed. The hand's
    impedance itself (paper, Passivity: "the human operator is assumed to be passive") steps
    with the device inside the ``master`` block.

    .. pydrake_system::

        name: operator
        input_ports:
        - pull (optional)
        output_ports:
        - p_des
        - hand_on
        - haptic_on

    The outputs are functions of time: they are sampled where they are read, i.e. at the
    ``master``'s event rate (``master.event_rate_hz``, 500 Hz by default; the schedule's
    segments last seconds and ramp linearly, so a 2 ms hold of the target moves it by at most
    2 ms of its ramp). A schedule with a goal-directed segment (``until_pull_N`` > 0: piloted
    until the target's pull is felt, the paper's third period) adds the ``pull`` input (the
    vision force's attractive part, N, 3) and a discrete state, one flag per segment: set
    once the pull reached ``until_pull_N``, checked every ``operator.reaction_time_s`` from
    one reaction time before the segment's end through its extension. While not set in the
    extension window the hand holds the segment's end target.

    - ``pull`` (3): the target's attraction, N, W.

    - ``p_des`` (3): the hand target, m, master frame = W (0 while the hand is off).
    - ``hand_on`` (1): 1.0 while the hand holds the handle (the dead-man / clutch), else 0.0.
    - ``haptic_on`` (1): 1.0 while the force feedback is displayed, else 0.0 (the paper's
      "haptic control state", Figs. 10-12).

    Args:
        params: the schedule (scenario ``operator``).
    """

    def __init__(self, *, params: OperatorParams):
        super().__init__()
        self.set_name("operator")
        self._model = OperatorModel(params)
        time = {self.time_ticket()}
        self._released = None
        if self._model.goal_directed:
            n = len(params.segments)
            self._pull_port = self.DeclareVectorInputPort("pull", 3)
            self._released = self.DeclareDiscreteState(n)
            self.DeclarePeriodicDiscreteUpdateEvent(params.reaction_time_s, 0.0, self._decide)
            time = {self.time_ticket(), self.xd_ticket()}
        self.DeclareVectorOutputPort("p_des", 3, self._calc_p_des, time)
        self.DeclareVectorOutputPort("hand_on", 1, self._calc_hand_on, time)
        self.DeclareVectorOutputPort("haptic_on", 1, self._calc_haptic_on, time)

    @property
    def model(self) -> OperatorModel:
        """The wrapped maths."""
        return self._model

    def _decide(self, context, discrete_state) -> EventStatus:
        deciding = self._model.deciding(context.get_time())
        if not deciding:
            return EventStatus.DidNothing()
        released = context.get_discrete_state(self._released).get_value()
        pull = None
        for i in deciding:
            if released[i]:
                continue
            if pull is None:
                pull = self._pull_port.Eval(context)
            if self._model.pulled(i, pull):
                discrete_state.get_mutable_vector(self._released).SetAtIndex(i, 1.0)
        return EventStatus.Succeeded()

    def _schedule(self, context):
        if self._released is None:
            return self._model.schedule(context.get_time())
        released = context.get_discrete_state(self._released).get_value()
        return self._model.schedule(context.get_time(), released)

    def _calc_p_des(self, context, output: BasicVector):
        p_des, _ = self._schedule(context)
        if p_des is None:
            output.SetZero()
        else:
            output.SetFromVector(p_des)

    def _calc_hand_on(self, context, output: BasicVector):
        p_des, _ = self._schedule(context)
        output.SetAtIndex(0, 0.0 if p_des is None else 1.0)

    def _calc_haptic_on(self, context, output: BasicVector):
        _, haptic = self._schedule(context)
        output.SetAtIndex(0, 1.0 if haptic else 0.0)
