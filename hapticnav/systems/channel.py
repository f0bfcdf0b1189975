"""The ``channel``: the master <-> slave link (delay, jitter, loss), both directions."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from hapticnav.systems.held import declare_held_outputs, declare_periodic_update
from hapticnav.teleop.channel import ChannelModel, ChannelParams


class Channel(LeafSystem):
    """Sampled, delayed, lossy link carrying ``v*`` and energy packets m->s, ``v_v`` s->m.

    .. pydrake_system::

        name: channel
        input_ports:
        - v_star_in
        - v_v_in
        - energy_packet_in (optional)
        output_ports:
        - v_star_out
        - v_v_out
        - energy_packet_out
        - energy_in_transit
        - energy_lost

    At each tick (period ``1 / params.rate_hz``, default 1 kHz) both directions sample their
    inputs into one packet each; a packet arrives after ``k = round(delay_s * rate_hz)`` ticks
    plus a uniform jitter of ``0 .. round(jitter_s * rate_hz)`` ticks, or is lost with
    probability ``loss_probability`` (seeded, reproducible). See
    :mod:`hapticnav.teleop.channel` for the exact rules. In short:

    - ``v_star_in`` -> ``v_star_out`` (3, m/s) and ``v_v_in`` -> ``v_v_out`` (3, m/s): the newest
      arrived sample, held on loss (zero-order hold), never NaN; before the first packet
      arrives, the first sample (handshake), so no jump from zero.
    - ``energy_packet_in`` (1, optional): the master's *cumulative* metered energy, J;
      unconnected = no energy is sent.
    - ``energy_packet_out`` (1): cumulative energy delivered, J; increments only when a packet
      with energy arrives (held values deliver nothing, lost packets' energy is lost).
    - ``energy_in_transit`` (1): energy in packets on their way, J.
    - ``energy_lost`` (1): cumulative energy in lost packets, J. Ledger:
      ``sent = energy_packet_out + energy_in_transit + energy_lost`` exactly.

    With the default zero delay, the output after the tick at ``t`` is the input at ``t``.

    Args:
        params: rate, delay, jitter, loss, seed (scenario ``channel``).
        outages_s: injected ``channel_blackout`` spans ``(t0, t1)``, s: every packet sent
            in one is lost, both directions.
        delay_spikes_s: injected ``delay_spike`` spans ``(t0, t1, extra_s)``.
    """

    def __init__(self, *, params: ChannelParams, outages_s=(), delay_spikes_s=()):
        super().__init__()
        self.set_name("channel")
        self._model = ChannelModel(params, outages_s=outages_s, delay_spikes_s=delay_spikes_s)
        self._v_star_in = self.DeclareVectorInputPort("v_star_in", 3)
        self._v_v_in = self.DeclareVectorInputPort("v_v_in", 3)
        self._energy_in = self.DeclareVectorInputPort("energy_packet_in", 1)
        self._buffer = self.DeclareDiscreteState(self._model.initial_state())
        (self._v_star_out, self._v_v_out, self._delivered) = declare_held_outputs(
            self, v_star_out=3, v_v_out=3, energy_packet_out=1
        )
        # The ledger's other two entries, read by the loggers only: computed from the buffer.
        buffer_ticket = {self.discrete_state_ticket(self._buffer)}
        self.DeclareVectorOutputPort(
            "energy_in_transit", 1, self._calc_in_transit, prerequisites_of_calc=buffer_ticket
        )
        self.DeclareVectorOutputPort(
            "energy_lost", 1, self._calc_lost, prerequisites_of_calc=buffer_ticket
        )
        declare_periodic_update(self, params.rate_hz, self._update)
        self._scalars = np.zeros(1)

    @property
    def model(self) -> ChannelModel:
        """The wrapped maths."""
        return self._model

    def _update(self, context, discrete_state):
        model = self._model
        x = discrete_state.get_mutable_value(self._buffer)
        energy = 0.0
        if self._energy_in.HasValue(context):
            energy = self._energy_in.Eval(context)[0]
        else:
            energy = model.energy_sent(x)
        model.step(x, self._v_star_in.Eval(context), self._v_v_in.Eval(context), energy)
        scalars = self._scalars
        scalars[0] = model.energy_delivered(x)
        discrete_state.set_value(self._v_star_out, model.v_star_out(x))
        discrete_state.set_value(self._v_v_out, model.v_v_out(x))
        discrete_state.set_value(self._delivered, scalars)

    def _buffer_of(self, context) -> np.ndarray:
        return context.get_discrete_state(self._buffer).get_value()

    def _calc_in_transit(self, context, output):
        output.SetAtIndex(0, self._model.energy_in_transit(self._buffer_of(context)))

    def _calc_lost(self, context, output):
        output.SetAtIndex(0, self._model.energy_lost(self._buffer_of(context)))
