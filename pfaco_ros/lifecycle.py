"""The managed (lifecycle) side of ``planner_node``: state gating and transition callbacks.

With the parameter ``lifecycle:=true`` the node offers the standard lifecycle services
(``~/change_state``, ``~/get_state``, ``~/get_available_states``,
``~/get_available_transitions``, ``~/get_transition_graph``) and the
``~/transition_event`` topic, as Nav2's servers do, and what it does depends on its state:

* unconfigured: no world; world inputs (``map``, ``obstacles``, ``obstacle_markers``),
  ``start_pose`` and ``goal_pose`` are refused, plans are answered ``NOT_ACTIVE``;
* inactive (configured): ``world_file`` is loaded and world inputs are taken, but goals are
  refused and plans answered ``NOT_ACTIVE``;
* active: everything, as without ``lifecycle``;
* finalized: the planner thread has stopped; nothing is planned.

``configure`` loads ``world_file``, ``activate`` opens planning, ``deactivate`` cancels the
running plan (``CANCELLED``) and clears the active goal, ``cleanup`` drops the world (and
the start, and the marker set), ``shutdown`` stops the planner thread.
``autostart:=true`` (the default) configures and activates the node at start. With
``lifecycle:=false`` (the default) the node is always active, offers none of these services
and behaves as it always did.
"""

from __future__ import annotations

import functools
from typing import Callable, Optional

from lifecycle_msgs.msg import State
from lifecycle_msgs.srv import ChangeState
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.lifecycle.node import LifecycleNodeMixin
from rclpy.node import Node

from .core.errors import PlanningError

#: Inputs that need a configured node (inactive or active): they make or place a world.
CONFIGURED_INPUTS = ('map', 'obstacles', 'obstacle_markers', 'start_pose')
#: Inputs that need an active node: a goal (refused at once, so that it never becomes the
#: flight loop's active goal) and ``'plan'``, a request about to be planned.
ACTIVE_INPUTS = ('goal_pose', 'plan')


class NotActiveError(PlanningError):
    """The managed node is not active: it plans nothing until it is activated."""

    code = 'NOT_ACTIVE'


class ManagedPlanner(LifecycleNode):
    """A node that is a Nav2-style managed node when its ``lifecycle`` parameter is true.

    Subclasses call :meth:`_init_node` instead of ``super().__init__`` and implement the
    hooks :meth:`_load_world_file`, :meth:`_drop_world`, :meth:`_cancel_plans` and
    :meth:`stop`.
    """

    def _init_node(self, node_name: str, **kwargs) -> None:
        """Run the first half of ``LifecycleNode.__init__``: the plain ``Node`` part."""
        # Why not ``LifecycleNode.__init__``: whether the lifecycle services exist
        # (``enable_communication_interface``) depends on the parameter ``lifecycle``, and
        # a parameter's value is only known once ``Node.__init__`` has resolved the
        # overrides (``-p``, params files keyed by the node's fully qualified name or
        # ``/**``, ``parameter_overrides``). Reading ``sys.argv`` or the context's
        # arguments ourselves would copy rcl's resolution rules and miss params files.
        # rclpy's ``LifecycleNode.__init__`` is exactly ``Node.__init__`` followed by
        # ``LifecycleNodeMixin.__init__``; we run the two steps ourselves with the
        # parameters declared in between (:meth:`_init_lifecycle`).
        Node.__init__(self, node_name, **kwargs)

    def _init_lifecycle(self, *, managed: bool) -> None:
        """Run the second half, the state machine and its services, if ``managed``.

        Unmanaged, the second half is skipped: even with
        ``enable_communication_interface=False`` rcl_lifecycle still creates the
        ``~/transition_event`` publisher, and ``lifecycle:=false`` must leave the node's
        interface as it was. Nothing of ``Node`` is overridden by the mixin, so the node is
        then a plain ``Node`` (the ``trigger_*`` methods are not available).
        """
        self._managed = managed
        if not managed:
            return
        LifecycleNodeMixin.__init__(self, enable_communication_interface=True)
        # rclpy 7.1.6 raises RCLError out of the change_state callback for a transition
        # the current state does not offer (activate when unconfigured): the executor
        # re-raises it from spin() and the process ends. Answer success=false instead, as
        # rclcpp's lifecycle node does.
        service = self._service_change_state
        service.callback = functools.partial(self._change_state, service.callback)

    def _change_state(self, change_state: Callable, request: ChangeState.Request,
                      response: ChangeState.Response) -> ChangeState.Response:
        try:
            return change_state(request, response)
        except _rclpy.RCLError as exc:
            self.get_logger().warn(
                f'lifecycle: transition {request.transition.label or request.transition.id} '
                f'refused in state {self.lifecycle_state}: {exc}')
            response.success = False
            return response

    def _start_lifecycle(self, *, autostart: bool) -> None:
        """Unmanaged: load the world now; managed: configure and activate if ``autostart``."""
        if not self._managed:
            self._load_world_file()
            return
        self.get_logger().info('managed node (lifecycle:=true): unconfigured'
                               + ('; autostart: configuring and activating' if autostart
                                  else '; waiting for configure on ~/change_state'))
        if autostart and self.trigger_configure() == TransitionCallbackReturn.SUCCESS:
            self.trigger_activate()

    def destroy_node(self) -> None:
        """Destroy the node, then its lifecycle state machine."""
        super().destroy_node()
        if self._managed:
            # rclpy's LifecycleNode leaves the state machine to the garbage collector,
            # which may finalise it after its node (seen: segfaults in processes forked
            # later by the same interpreter, e.g. flake8's workers in the test run).
            self._state_machine.destroy_when_not_in_use()

    # ---------------------------------------------------------------- state
    @property
    def lifecycle_state(self) -> str:
        """Return the lifecycle state's label ('active' when not managed)."""
        if not self._managed:
            return 'active'
        return self._state_machine.current_state[1]

    def _refusal(self, what: str) -> Optional[NotActiveError]:
        """Return why the input or request ``what`` is refused in this state, or None.

        ``what`` is an input topic or ``'plan'`` (a request about to be planned); see
        :data:`CONFIGURED_INPUTS` and :data:`ACTIVE_INPUTS`; other inputs (``odom``) are
        always taken.
        """
        if not self._managed:
            return None
        state_id, label = self._state_machine.current_state
        if state_id == State.PRIMARY_STATE_ACTIVE:
            return None
        if what not in ACTIVE_INPUTS and (what not in CONFIGURED_INPUTS
                                          or state_id == State.PRIMARY_STATE_INACTIVE):
            return None
        how = {State.PRIMARY_STATE_UNCONFIGURED: 'configure and activate it',
               State.PRIMARY_STATE_INACTIVE: 'activate it'}.get(
                   state_id, 'it has been shut down; start a new one')
        return NotActiveError(f'{self.get_fully_qualified_name()} is {label} (lifecycle): '
                              f'{how} with {self.get_fully_qualified_name()}/change_state')

    # ---------------------------------------------------------- transitions
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Load ``world_file`` (an unreadable one is reported; maps can still come)."""
        self._load_world_file()
        return self._entered('inactive (configured)')

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Start planning."""
        return self._entered('active')

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop planning: cancel the running plan and the active goal; waiting: NOT_ACTIVE."""
        self._cancel_plans('deactivate')
        return self._entered('inactive')

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Drop the world; the next configure loads ``world_file`` again."""
        self._drop_world()
        return self._entered('unconfigured (world dropped)')

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Stop the planner thread (waiting calls get an empty path)."""
        self.stop()
        return self._entered('finalized')

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        """Recover from a transition that raised: drop the world, back to unconfigured."""
        self.get_logger().error(f'lifecycle transition from {state.label} failed: '
                                'back to unconfigured')
        self._cancel_plans('deactivate')
        self._drop_world()
        return TransitionCallbackReturn.SUCCESS

    def _entered(self, label: str) -> TransitionCallbackReturn:
        self.get_logger().info(f'lifecycle: {label}')
        return TransitionCallbackReturn.SUCCESS

    # ------------------------------------------------- hooks of the planner node
    def _load_world_file(self) -> None:
        raise NotImplementedError

    def _drop_world(self) -> None:
        raise NotImplementedError

    def _cancel_plans(self, reason: str) -> None:
        raise NotImplementedError

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the planner thread."""
        raise NotImplementedError
