<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="grabtwin_luff_drive"
  guid="{99b89766-880b-4fa2-a1ab-953bdf9c9f0c}"
  description="Luffing drive of a diaphragm-wall hydraulic grab: critically centred 4/3 proportional valve with spool lag, relief and make-up valves, differential mast cylinders in parallel with stroke-dependent chamber volumes"
  generationTool="grabtwin"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="grabtwin_luff_drive"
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
      <File name="luff_drive.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="1"/>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="Pa"><BaseUnit kg="1" m="-1" s="-2"/></Unit>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logStatusError" description="Errors: invalid parameters, failed steps, illegal calls"/>
    <Category name="logAll" description="Debug messages"/>
  </LogCategories>

  <DefaultExperiment startTime="0.0" stopTime="5.0" stepSize="0.001"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="cylinders" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="Mast cylinders in parallel">
      <Integer start="2" min="1"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="piston_diameter_m" valueReference="1" causality="parameter" variability="fixed" initial="exact"
      description="Piston (bore) diameter">
      <Real unit="m" start="0.22" min="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="rod_diameter_m" valueReference="2" causality="parameter" variability="fixed" initial="exact"
      description="Rod diameter, smaller than the piston diameter">
      <Real unit="m" start="0.15" min="0"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="line_volume_m3" valueReference="3" causality="parameter" variability="fixed" initial="exact"
      description="Dead volume of each chamber side (all cylinders, hoses included) at its shortest">
      <Real unit="m3" start="4.0e-3" min="0"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="bulk_modulus_pa" valueReference="4" causality="parameter" variability="fixed" initial="exact"
      description="Effective bulk modulus, hose compliance included">
      <Real unit="Pa" start="1.0e9" min="0"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="supply_pressure_pa" valueReference="5" causality="parameter" variability="fixed" initial="exact"
      description="Pressure at the valve's P port">
      <Real unit="Pa" start="3.0e7" min="0"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="tank_pressure_pa" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="Pressure at the valve's T port and of the make-up supply">
      <Real unit="Pa" start="5.0e5" min="0"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="relief_pressure_pa" valueReference="7" causality="parameter" variability="fixed" initial="exact"
      description="Setting of the chamber relief valves (ideal, zero override)">
      <Real unit="Pa" start="3.2e7" min="0"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="valve_rated_flow_m3_s" valueReference="8" causality="parameter" variability="fixed" initial="exact"
      description="Flow of a fully open metering edge at the rated pressure drop">
      <Real unit="m3/s" start="2.0e-3" min="0"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="valve_rated_dp_pa" valueReference="9" causality="parameter" variability="fixed" initial="exact"
      description="Rated pressure drop per metering edge">
      <Real unit="Pa" start="1.0e6" min="0"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="valve_time_constant_s" valueReference="10" causality="parameter" variability="fixed" initial="exact"
      description="First-order spool lag">
      <Real unit="s" start="0.05" min="0"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="stroke_max_m" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="Stroke between luff_min and luff_max (cylinder length difference)">
      <Real unit="m" start="0.634" min="0"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="p_piston_start" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="Piston-side pressure at the start">
      <Real unit="Pa" start="5.0e5"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="p_rod_start" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="Rod-side pressure at the start">
      <Real unit="Pa" start="5.0e5"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="valve_cmd" valueReference="20" causality="input" variability="continuous"
      description="Valve command, -1 .. 1 (positive opens supply to the piston side); saturated at +-1">
      <Real unit="1" start="0.0" min="-1" max="1"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="stroke" valueReference="21" causality="input" variability="continuous"
      description="Cylinder stroke: length minus its length at luff_min, 0 .. stroke_max_m">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="stroke_rate" valueReference="22" causality="input" variability="continuous"
      description="Rate of the stroke, positive extends">
      <Real unit="m/s" start="0.0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="force" valueReference="30" causality="output" variability="continuous" initial="calculated"
      description="Force of all cylinders together along the cylinder axis; positive extends (raises the boom)">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="p_piston" valueReference="31" causality="output" variability="continuous" initial="calculated"
      description="Piston-side pressure">
      <Real unit="Pa"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="p_rod" valueReference="32" causality="output" variability="continuous" initial="calculated"
      description="Rod-side pressure">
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
