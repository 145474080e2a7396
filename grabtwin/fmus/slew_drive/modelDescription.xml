<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="grabtwin_slew_drive"
  guid="{baa0ebc3-1328-4c60-8200-f899d1601888}"
  description="Slew drive of a diaphragm-wall hydraulic grab: critically centred 4/3 proportional valve with spool lag, relief and make-up valves, two compressible lines, hydraulic motors geared to the slew ring"
  generationTool="grabtwin"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="grabtwin_slew_drive"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="slew_drive.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="1"/>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
    <Unit name="m3/(s.Pa)"><BaseUnit kg="-1" m="4" s="1"/></Unit>
    <Unit name="rad/s"><BaseUnit s="-1" rad="1"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logStatusError" description="Errors: invalid parameters, failed steps, illegal calls"/>
    <Category name="logAll" description="Debug messages"/>
  </LogCategories>

  <DefaultExperiment startTime="0.0" stopTime="5.0" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="motors" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="Hydraulic motors in parallel">
      <Integer start="2" min="1"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="motor_displacement_m3" valueReference="1" causality="parameter" variability="fixed" initial="exact"
      description="Displacement per motor and motor revolution">
      <Real unit="m3" start="1.8e-4" min="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="gear_ratio" valueReference="2" causality="parameter" variability="fixed" initial="exact"
      description="Motor revolutions per carriage revolution">
      <Real unit="1" start="190.0" min="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="mech_efficiency" valueReference="3" causality="parameter" variability="fixed" initial="exact"
      description="Factor on the torque from the pressure difference, 0 &lt; x &lt;= 1">
      <Real unit="1" start="0.92" min="0" max="1"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="line_volume_m3" valueReference="4" causality="parameter" variability="fixed" initial="exact"
      description="Volume of each line, valve to motor ports, all motors, hoses included">
      <Real unit="m3" start="6.0e-3" min="0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="bulk_modulus_pa" valueReference="5" causality="parameter" variability="fixed" initial="exact"
      description="Effective bulk modulus, hose compliance included">
      <Real unit="Pa" start="1.0e9" min="0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="leakage_m3_s_pa" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="Cross-port leakage conductance, flow A to B per pressure difference">
      <Real unit="m3/(s.Pa)" start="2.0e-12" min="0"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="supply_pressure_pa" valueReference="7" causality="parameter" variability="fixed" initial="exact"
      description="Pressure at the valve's P port">
      <Real unit="Pa" start="3.0e7" min="0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="tank_pressure_pa" valueReference="8" causality="parameter" variability="fixed" initial="exact"
      description="Pressure at the valve's T port and of the make-up supply">
      <Real unit="Pa" start="5.0e5" min="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="relief_pressure_pa" valueReference="9" causality="parameter" variability="fixed" initial="exact"
      description="Setting of the line relief valves (ideal, zero override)">
      <Real unit="Pa" start="3.2e7" min="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="valve_rated_flow_m3_s" valueReference="10" causality="parameter" variability="fixed" initial="exact"
      description="Flow of a fully open metering edge at the rated pressure drop">
      <Real unit="m3/s" start="3.5e-3" min="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="valve_rated_dp_pa" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="Rated pressure drop per metering edge">
      <Real unit="Pa" start="1.0e6" min="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="valve_time_constant_s" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="First-order spool lag">
      <Real unit="s" start="0.05" min="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="p_a_start" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="Pressure of line A at the start">
      <Real unit="Pa" start="5.0e5"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="p_b_start" valueReference="14" causality="parameter" variability="fixed" initial="exact"
      description="Pressure of line B at the start">
      <Real unit="Pa" start="5.0e5"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="valve_cmd" valueReference="20" causality="input" variability="continuous"
      description="Valve command, -1 .. 1 (positive opens supply to A); saturated at +-1">
      <Real unit="1" start="0.0" min="-1" max="1"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="omega" valueReference="21" causality="input" variability="continuous"
      description="Upper-carriage slew rate about +z">
      <Real unit="rad/s" start="0.0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="torque" valueReference="30" causality="output" variability="continuous" initial="calculated"
      description="Drive torque on the carriage about +z; positive accelerates the slew positive">
      <Real unit="N.m"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="p_a" valueReference="31" causality="output" variability="continuous" initial="calculated"
      description="Pressure of line A (motor port fed for positive slew)">
      <Real unit="Pa"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="p_b" valueReference="32" causality="output" variability="continuous" initial="calculated"
      description="Pressure of line B">
      <Real unit="Pa"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="spool" valueReference="33" causality="output" variability="continuous" initial="calculated"
      description="Spool position, -1 .. 1">
      <Real unit="1"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <!-- outputs are states of the FMU: no direct feedthrough from the inputs -->
      <Unknown index="18" dependencies=""/>
      <Unknown index="19" dependencies=""/>
      <Unknown index="20" dependencies=""/>
      <Unknown index="21" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
