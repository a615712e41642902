<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="3.0" modelName="Sampler3Fixed" instantiationToken="{5b74a9c4-7607-4053-9e58-aec4e3d6a219}"
    description="Discrete controller at a fixed periodic input clock (interval: the parameter period): u = K x and a tick count at each tick"
    generationTool="hand-written (tests/c_fmus3)" variableNamingConvention="flat">
  <CoSimulation modelIdentifier="Sampler3Fixed" canHandleVariableCommunicationStepSize="true"
      canGetAndSetFMUState="true" canSerializeFMUState="true" hasEventMode="true"/>
  <UnitDefinitions>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="V"><BaseUnit kg="1" m="2" s="-3" A="-1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="V/m"><BaseUnit kg="1" m="1" s="-3" A="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="Each tick of the clock."/>
    <Category name="logStatusError" description="Messages with fmi3Error status."/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.1"/>
  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous" unit="s"
        description="simulation time"/>
    <Clock name="tick" valueReference="1" causality="input" variability="discrete" intervalVariability="fixed"
        description="the sample clock: ticks at start + delay + k * period"/>
    <Float64 name="x" valueReference="2" causality="input" variability="discrete" clocks="1" start="0.0" unit="m"
        description="measurement, sampled at each tick"/>
    <Float64 name="u" valueReference="3" causality="output" variability="discrete" clocks="1" initial="exact"
        start="0.0" unit="V" description="control: K x at the last tick (its start value before the first)"/>
    <Int32 name="count" valueReference="4" causality="output" variability="discrete" clocks="1" initial="exact"
        start="0" description="number of ticks so far"/>
    <Float64 name="K" valueReference="5" causality="parameter" variability="fixed" start="1.0" unit="V/m"
        description="gain"/>
    <Int32 name="iterations" valueReference="6" causality="parameter" variability="fixed" start="1"
        description="fmi3UpdateDiscreteStates calls each event mode takes (discreteStatesNeedUpdate until then)"/>
    <Float64 name="event_after" valueReference="7" causality="parameter" variability="fixed" start="0.0" unit="s"
        description="a time event so long after each tick (nextEventTime); 0: none"/>
    <Boolean name="step_events" valueReference="8" causality="parameter" variability="fixed" start="false"
        description="each fmi3DoStep asks for event mode (eventHandlingNeeded)"/>
    <Int32 name="events" valueReference="9" causality="output" variability="discrete" initial="exact" start="0"
        description="event modes completed"/>
    <Int32 name="last_tick" valueReference="10" causality="parameter" variability="fixed" start="0"
        description="the tick that ends the simulation (terminateSimulation); 0: none"/>
    <Float64 name="period" valueReference="11" causality="parameter" variability="fixed" start="0.1" unit="s"
        min="0.0" description="interval of tick (> 0)"/>
    <Float64 name="delay" valueReference="12" causality="parameter" variability="fixed" start="0.0" unit="s"
        min="0.0" description="shift of tick: its first tick is at the start time + delay"/>
  </ModelVariables>
  <ModelStructure>
    <Output valueReference="3" dependencies="2"/>
    <Output valueReference="4" dependencies=""/>
    <Output valueReference="9" dependencies=""/>
  </ModelStructure>
</fmiModelDescription>
