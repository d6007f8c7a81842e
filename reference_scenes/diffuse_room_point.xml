<?xml version="1.0" encoding="utf-8"?>
<!-- A diffuse sphere in a closed diffuse room under a point light, path traced: interreflection is what ambient must stand for. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="8"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="70"/>
        <transform name="to_world">
            <lookat origin="0, 2, 2.9" target="0, 1, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="64"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="160"/>
            <integer name="height" value="120"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="walls">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6, 0.6, 0.6"/>
        </bsdf>
    </bsdf>
    <shape type="cube" id="room">
        <transform name="to_world">
            <scale x="3" y="2" z="3"/>
            <translate y="2"/>
        </transform>
        <ref id="walls"/>
    </shape>
    <bsdf type="diffuse" id="clay">
        <rgb name="reflectance" value="0.7, 0.5, 0.3"/>
    </bsdf>
    <shape type="sphere" id="ball">
        <point name="center" value="0, 0.8, 0"/>
        <float name="radius" value="0.8"/>
        <ref id="clay"/>
    </shape>
    <emitter type="point" id="lamp">
        <point name="position" value="1, 3.5, 1"/>
        <rgb name="intensity" value="20, 20, 20"/>
    </emitter>
</scene>
