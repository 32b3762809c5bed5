<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="3.0"
  modelName="Faulty"
  description="laneplay's single-track vehicle model, built for the fault tests (tests/fmus/vehicle/single_track.c, LANEPLAY_FAULTS): (docs/model.md, eq. 1-2, 'The integration scheme'), one physics step per communication step"
  generationTool="laneplay tests/fmus/vehicle (hand-written C)"
  instantiationToken="{9d2b7c41-6e0a-4f53-8b1d-3c5e7a9f0b12}">

  <CoSimulation
    modelIdentifier="Faulty"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUState="false"
    canSerializeFMUState="false"/>

  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="N/rad"><BaseUnit kg="1" m="1" s="-2" rad="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logStatusError" description="Errors"/>
    <Category name="logStatusWarning" description="Warnings"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>

  <ModelVariables>
    <Float64 name="time" valueReference="0" causality="independent" variability="continuous"/>
    <Float64 name="accel" valueReference="1" causality="input" variability="continuous" unit="m/s2" start="0" description="Commanded longitudinal acceleration, held over the step"/>
    <Float64 name="steer" valueReference="2" causality="input" variability="continuous" unit="rad" start="0" description="Front steering angle, held over the step"/>
    <Float64 name="x" valueReference="3" causality="output" variability="continuous" unit="m" description="Centre, world x"/>
    <Float64 name="y" valueReference="4" causality="output" variability="continuous" unit="m" description="Centre, world y (left positive)"/>
    <Float64 name="heading" valueReference="5" causality="output" variability="continuous" unit="rad"/>
    <Float64 name="speed" valueReference="6" causality="output" variability="continuous" unit="m/s" description="Longitudinal speed in the body frame"/>
    <Float64 name="lateral_speed" valueReference="7" causality="output" variability="continuous" unit="m/s" description="Lateral speed in the body frame"/>
    <Float64 name="yaw_rate" valueReference="8" causality="output" variability="continuous" unit="rad/s"/>
    <Float64 name="applied_accel" valueReference="9" causality="output" variability="continuous" unit="m/s2" description="The acceleration applied over the last step (a car at rest does not brake into reverse)"/>
    <Float64 name="x0" valueReference="10" causality="parameter" variability="fixed" unit="m" start="0"/>
    <Float64 name="y0" valueReference="11" causality="parameter" variability="fixed" unit="m" start="0"/>
    <Float64 name="heading0" valueReference="12" causality="parameter" variability="fixed" unit="rad" start="0"/>
    <Float64 name="speed0" valueReference="13" causality="parameter" variability="fixed" unit="m/s" start="0"/>
    <Float64 name="mass" valueReference="14" causality="parameter" variability="fixed" unit="kg" start="1093.3"/>
    <Float64 name="yaw_inertia" valueReference="15" causality="parameter" variability="fixed" unit="kg.m2" start="1791.6"/>
    <Float64 name="lf" valueReference="16" causality="parameter" variability="fixed" unit="m" start="1.156"/>
    <Float64 name="lr" valueReference="17" causality="parameter" variability="fixed" unit="m" start="1.423"/>
    <Float64 name="cf" valueReference="18" causality="parameter" variability="fixed" unit="N/rad" start="129697"/>
    <Float64 name="cr" valueReference="19" causality="parameter" variability="fixed" unit="N/rad" start="105400"/>
    <Int32 name="fault" valueReference="20" causality="parameter" variability="fixed" start="0" description="From fault_at on: 0 none, 1 one Warning, 2 Discard, 3 Error, 4 Fatal, 5 SIGSEGV, 6 hang, 7 exit(3)"/>
    <Float64 name="fault_at" valueReference="21" causality="parameter" variability="fixed" unit="s" start="0"/>
  </ModelVariables>

  <ModelStructure>
    <Output valueReference="3"/>
    <Output valueReference="4"/>
    <Output valueReference="5"/>
    <Output valueReference="6"/>
    <Output valueReference="7"/>
    <Output valueReference="8"/>
    <Output valueReference="9"/>
  </ModelStructure>

</fmiModelDescription>
