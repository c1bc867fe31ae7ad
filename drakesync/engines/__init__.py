"""The engines behind one interface (`drakesync.engines.base.Engine`): each
takes a `Plan` (`drakesync.plan.prepare`), says with `check(plan)` why it
cannot run it faithfully (nothing where it can), and `run(plan)` returns a
`Result`.  The Diagram engine is `engines.diagram`; the exact and the native
engines are the packages `drakesync.exact` and `drakesync.native`;
`drakesync.simulate` chooses among them."""
