"""The sim node's services: ~/reset, ~/pause, ~/step (std_srvs), for DDS and Foxglove clients alike. Each
reaches the world through the stepper's guarded entry."""
from __future__ import annotations

import time

from rclpy.parameter import Parameter
from std_srvs.srv import SetBool, Trigger

from atom_previz.engine import SimulationError


class Services:
    """The callbacks (request, response) -> response of the node's services."""

    def __init__(self, node):
        self.node = node

    def kinds(self) -> dict:
        """short name -> (service type name, srv class, callback)."""
        return {"reset": ("std_srvs/srv/Trigger", Trigger, self.reset),
                "pause": ("std_srvs/srv/SetBool", SetBool, self.pause),
                "step": ("std_srvs/srv/Trigger", Trigger, self.step)}

    def reset(self, request, response):
        """Back to the scene's initial state at its start time; held commands dropped; a new bag if recording."""
        n = self.node
        n.stepper.join()

        def restart():
            n.stepper.reset(time.monotonic(), n.p["real_time_factor"])
            n.commands.clear()
            with n.stepper.world() as w:
                n.inputs.apply(w)
                w.control.force[:] = 0.0

        n.recording.reset(restart)
        n.publish_all()
        response.success = True
        response.message = f"reset to the initial state of {n.model.name}, time {n.model.start_time:g}"
        return response

    def pause(self, request, response):
        """data: true pauses, false runs (parameter `paused`)."""
        n = self.node
        n.stepper.join()
        result = n.set_parameters([Parameter("paused", value=bool(request.data))])[0]
        response.success = result.successful
        with n.stepper.world() as w:
            response.message = (f"{'paused' if n.p['paused'] else 'running'} at t = {w.state.time:.9g} "
                                f"(step {w.state.step})" if result.successful else result.reason)
        return response

    def step(self, request, response):
        """One step while paused."""
        n = self.node
        response.success = False
        if not n.p["paused"]:
            response.message = "not paused: call ~/pause with data: true first"
            return response
        if n.fault:
            response.message = f"stopped by a blow-up ({n.fault}); call ~/reset"
            return response
        with n.stepper.world() as w:
            n.inputs.apply(w)
        try:
            n.stepper.step_once()
        except SimulationError as e:
            response.message = str(e)
            return response
        with n.stepper.world() as w:
            n.inputs.apply(w)
            n.recording.state()
            response.message = f"t = {w.state.time:.9g} (step {w.state.step})"
        n.publish_all()
        response.success = True
        return response
